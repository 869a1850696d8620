"""Logins: checking a password under a throttle, and sessions that the server can end.

The signed cookie holds only a random token; the `user_session` row it names is what makes a request
logged in. Logout revokes that row and a password change revokes all of the user's rows, so a cookie
copied before either reads and writes nothing afterwards. Failed logins are throttled per account and
per client before any password is hashed, and every failure is audited. Used by the JSON API and the
login page alike."""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import timedelta

from sqlmodel import Session, col, delete, func, select, update

from app.core.security import hash_password, new_csrf_token, verify_password
from app.models import AuditEvent, LoginFailure, User, UserSession, utcnow

SESSION_LIFETIME = timedelta(hours=12)
THROTTLE_WINDOW = timedelta(minutes=15)
MAX_FAILURES_PER_ACCOUNT = 5
MAX_FAILURES_PER_CLIENT = 20


@dataclass(frozen=True)
class Throttled(Exception):
    retry_after_s: int


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def _normal(email: str) -> str:
    return email.strip().lower()[:255]


def check_throttle(session: Session, email: str, client: str) -> None:
    """Raises Throttled when this account or this client failed too often in the window."""
    since = utcnow() - THROTTLE_WINDOW
    for column, value, limit in ((LoginFailure.email, _normal(email), MAX_FAILURES_PER_ACCOUNT),
                                 (LoginFailure.client, client[:64], MAX_FAILURES_PER_CLIENT)):
        count, oldest = session.exec(select(func.count(), func.min(LoginFailure.at))
                                     .where(column == value, LoginFailure.at >= since)).one()
        if count >= limit:
            raise Throttled(max(1, int((oldest + THROTTLE_WINDOW - utcnow()).total_seconds()) + 1))


def authenticate(session: Session, email: str, password: str, client: str) -> User | None:
    """The user, or None after recording the failure. Raises Throttled before hashing anything."""
    check_throttle(session, email, client)
    user = session.exec(select(User).where(User.email == _normal(email))).first()
    if verify_password(password, user.hashed_password if user else None) and user.is_active:
        session.exec(delete(LoginFailure).where(LoginFailure.email == _normal(email)))
        return user
    session.add(LoginFailure(email=_normal(email), client=client[:64]))
    session.add(AuditEvent(user_id=user.id if user else None, action="login_failed", target_type="user",
                           target_id=user.id if user else None, detail={"email": _normal(email), "client": client}))
    session.commit()
    return None


def start_session(request, session: Session, user: User) -> str:  # noqa: ANN001 - a Starlette request
    """Log `user` in on this request's cookie; returns the session's CSRF token."""
    token = secrets.token_urlsafe(32)
    now = utcnow()
    session.add(UserSession(token_hash=_digest(token), user_id=user.id, created_at=now,
                            expires_at=now + SESSION_LIFETIME))
    session.exec(delete(UserSession).where(UserSession.user_id == user.id, col(UserSession.expires_at) < now))
    session.add(AuditEvent(user_id=user.id, action="login", target_type="user", target_id=user.id))
    session.commit()
    request.session.clear()
    request.session["sid"] = token
    request.session["csrf"] = csrf = new_csrf_token()
    return csrf


def session_user(request, session: Session) -> User | None:  # noqa: ANN001
    """The user of a live, unrevoked, unexpired session, or None."""
    token = request.session.get("sid")
    if not isinstance(token, str):
        return None
    row = session.get(UserSession, _digest(token))
    if row is None or row.revoked_at is not None or row.expires_at <= utcnow():
        return None
    user = session.get(User, row.user_id)
    return user if user is not None and user.is_active else None


def end_session(request, session: Session) -> None:  # noqa: ANN001
    token = request.session.get("sid")
    if isinstance(token, str):
        session.exec(update(UserSession).where(UserSession.token_hash == _digest(token))
                     .values(revoked_at=utcnow()))
        session.commit()
    request.session.clear()


def revoke_sessions(session: Session, user_id: int) -> None:
    """Ends every live session of the user (the caller commits)."""
    session.exec(update(UserSession).where(UserSession.user_id == user_id, col(UserSession.revoked_at).is_(None))
                 .values(revoked_at=utcnow()))


def change_password(request, session: Session, user: User, current: str, new: str) -> str | None:  # noqa: ANN001
    """Sets the new password and ends every session of the user, then logs this request in again.
    Returns the new CSRF token, or None when `current` is wrong."""
    if not verify_password(current, user.hashed_password):
        return None
    user.hashed_password = hash_password(new)
    session.add(user)
    revoke_sessions(session, user.id)
    session.add(AuditEvent(user_id=user.id, action="password_change", target_type="user", target_id=user.id))
    session.commit()
    return start_session(request, session, user)
