"""User accounts: created by `lesionmap createuser`, the demo and tests alike."""

from __future__ import annotations

from sqlmodel import select

from app.core.db import session_scope
from app.core.security import hash_password
from app.models import AuditEvent, User, UserCreate
from app.services.logins import revoke_sessions


def create_user(email: str, password: str, role: str = "physician", name: str = "", update: bool = False,
                by: dict[str, str] | None = None) -> int:
    """The new (or, with `update`, reset) user's id; a user that exists without `update` is refused.
    Audited with `by`, who made the change (the command line's OS account; a test or the demo: none)."""
    data = UserCreate(email=email.strip().lower(), password=password, role=role, full_name=name)
    with session_scope() as session:
        user = session.exec(select(User).where(User.email == data.email)).first()
        if user and not update:
            raise ValueError(f"user {data.email} exists (use --update to reset it)")
        existed = user is not None
        user = user or User(email=data.email, hashed_password="")
        user.hashed_password = hash_password(data.password)
        user.role, user.full_name, user.is_active = data.role, data.full_name, True
        session.add(user)
        session.flush()
        if update:  # a reset password, like a changed one, ends every session logged in with the old
            revoke_sessions(session, user.id)
        session.add(AuditEvent(user_id=None, action="user_update" if existed else "user_create", target_type="user",
                               target_id=user.id, detail={"email": data.email, "role": data.role, **(by or {})}))
        return user.id
