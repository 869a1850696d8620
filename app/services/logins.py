"""Logins: checking a password under a throttle, and sessions that the server can end.

The signed cookie holds only a random token; the `user_session` row it names is what makes a request
logged in. Logout revokes that row and a password change revokes all of the user's rows, so a cookie
copied before either reads and writes nothing afterwards. Used by the JSON API and the login page alike.

Failed logins are throttled before any password is hashed, and every failure is audited:
- per client, a hard limit (MAX_FAILURES_PER_CLIENT in the window): one address guessing is stopped;
- per account, a growing delay: after FREE_FAILURES_PER_ACCOUNT failures the next attempt waits
  FIRST_DELAY, doubling with each further failure up to the window. Attempts during the wait are
  refused unrecorded, so many clients guessing together still get about one guess per wait, and the
  right password works as soon as the wait is over;
- a browser the physician logged in from before carries a device cookie (DEVICE_LIFETIME, signed with
  the secret key and the password hash, so a password change voids it) and skips the account's delay:
  a stranger's wrong guesses slow the account down for unknown clients, never for the physician's own
  browser. A stolen device cookie gets no more than the per-client limit."""

from __future__ import annotations

import hashlib
import math
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timedelta

from itsdangerous import BadSignature, URLSafeTimedSerializer
from sqlmodel import Session, col, delete, func, select, update

from app.core.config import get_settings
from app.core.security import hash_password, new_csrf_token, verify_password
from app.models import AuditEvent, LoginFailure, User, UserSession, utcnow

SESSION_LIFETIME = timedelta(hours=12)
THROTTLE_WINDOW = timedelta(minutes=15)
FREE_FAILURES_PER_ACCOUNT = 5
FIRST_DELAY = timedelta(seconds=15)
MAX_FAILURES_PER_CLIENT = 20
DEVICE_LIFETIME = timedelta(days=90)
DEVICE_COOKIE = "lesionmap_device_{user_id}"  # one per account, so that physicians may share a browser


@dataclass(frozen=True)
class Throttled(Exception):
    retry_after_s: int


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def _normal(email: str) -> str:
    return email.strip().lower()[:255]


def _wait(until: datetime) -> Throttled:
    return Throttled(max(1, math.ceil((until - utcnow()).total_seconds())))


def account_delay(failures: int) -> timedelta:
    """How long the account waits after its latest failure, with `failures` in the window."""
    if failures < FREE_FAILURES_PER_ACCOUNT:
        return timedelta(0)
    return min(FIRST_DELAY * 2 ** (failures - FREE_FAILURES_PER_ACCOUNT), THROTTLE_WINDOW)


def check_throttle(session: Session, email: str, client: str, known_device: bool = False) -> None:
    """Raises Throttled while this client is over its limit, or this account's delay runs (unless the
    attempt comes from a device the account logged in from)."""
    since = utcnow() - THROTTLE_WINDOW
    count, oldest = session.exec(select(func.count(), func.min(LoginFailure.at))
                                 .where(LoginFailure.client == client[:64], LoginFailure.at >= since)).one()
    if count >= MAX_FAILURES_PER_CLIENT:
        raise _wait(oldest + THROTTLE_WINDOW)
    if known_device:
        return
    count, newest = session.exec(select(func.count(), func.max(LoginFailure.at))
                                 .where(LoginFailure.email == _normal(email), LoginFailure.at >= since)).one()
    if count and newest + account_delay(count) > utcnow():
        raise _wait(newest + account_delay(count))


def _device_signer(user: User) -> URLSafeTimedSerializer:
    return URLSafeTimedSerializer(f"{get_settings().secret_key}|{user.hashed_password}", salt="lesionmap.device")


def device_token(user: User) -> str:
    """The device cookie's value for a browser `user` just logged in from."""
    return _device_signer(user).dumps(user.id)


def is_known_device(user: User | None, token: str | None) -> bool:
    if user is None or not token:
        return False
    try:
        return _device_signer(user).loads(token, max_age=DEVICE_LIFETIME.total_seconds()) == user.id
    except BadSignature:
        return False


def authenticate(session: Session, email: str, password: str, client: str,
                 devices: Mapping[str, str] | None = None) -> User | None:
    """The user, or None after recording the failure. Raises Throttled before hashing anything.
    `devices`: the request's cookies, where a device cookie of this account may be."""
    user = session.exec(select(User).where(User.email == _normal(email))).first()
    known = user is not None and is_known_device(user, (devices or {}).get(DEVICE_COOKIE.format(user_id=user.id)))
    check_throttle(session, email, client, known)
    if verify_password(password, user.hashed_password if user else None) and user.is_active:
        session.exec(delete(LoginFailure).where(LoginFailure.email == _normal(email)))
        return user
    session.add(LoginFailure(email=_normal(email), client=client[:64]))
    session.add(AuditEvent(user_id=user.id if user else None, action="login_failed", target_type="user",
                           target_id=user.id if user else None,
                           detail={"email": _normal(email), "client": client, "known_device": known}))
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
    row = session.get(UserSession, _digest(token)) if isinstance(token, str) else None
    if row is not None and row.revoked_at is None:
        row.revoked_at = utcnow()
        session.add(row)
        session.add(AuditEvent(user_id=row.user_id, action="logout", target_type="user", target_id=row.user_id))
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
