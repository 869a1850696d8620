"""Audit events written from read requests (a video opened, a record exported): their own short write
transaction, since a GET's session is read-only. Writes that change a record add their AuditEvent to
the same transaction instead, so that the change and its audit commit together."""

from __future__ import annotations

from typing import Any

from app.core.db import session_scope
from app.models import AuditEvent


def audit_read(user_id: int | None, action: str, target_type: str, target_id: int | None, **detail: Any) -> None:
    with session_scope() as session:
        session.add(AuditEvent(user_id=user_id, action=action, target_type=target_type, target_id=target_id,
                               detail=detail))
