"""Audit events in their own short write transaction: for read requests (a video opened, a record
exported), whose session is read-only, and for the command line. Writes that change a record add their AuditEvent to the
same transaction instead, so that the change and its audit commit together."""

from __future__ import annotations

import getpass
import os
from typing import Any

from app.core.db import session_scope
from app.models import AuditEvent


def audit_now(user_id: int | None, action: str, target_type: str, target_id: int | None, **detail: Any) -> None:
    with session_scope() as session:
        session.add(AuditEvent(user_id=user_id, action=action, target_type=target_type, target_id=target_id,
                               detail=detail))


def cli_actor() -> dict[str, str]:
    """Who acted, for an event from the command line (no user is logged in there): the OS account."""
    try:
        account = getpass.getuser()
    except (KeyError, OSError):  # no login name and no passwd entry (a bare container)
        account = f"uid {os.getuid()}"
    return {"via": "cli", "os_user": account}
