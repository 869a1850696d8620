"""Dependencies shared by routers: sessions, the current user, CSRF, and ownership checks."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, TypeVar

from fastapi import Depends, HTTPException, Request, Response
from sqlmodel import Session

from app.api.fields import DbId
from app.core.config import Settings, get_settings
from app.core.db import get_engine, write_bind
from app.core.security import csrf_matches
from app.models import Procedure, Role, User
from app.services.logins import (
    DEVICE_COOKIE,
    DEVICE_LIFETIME,
    Throttled,
    authenticate,
    device_token,
    session_user,
)

SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}
Row = TypeVar("Row")


class LoginRequired(Exception):
    """Raised for pages; turned into a redirect to /login by the app's handler."""


def get_db(request: Request) -> Iterator[Session]:
    engine = get_engine()
    bind = engine if request.method in SAFE_METHODS else write_bind(engine)
    with Session(bind) as session:
        yield session


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def _is_api(request: Request) -> bool:
    return request.url.path.startswith(("/api/", "/openapi.json", "/docs"))


async def check_csrf(request: Request) -> None:
    """State-changing requests must carry the session's token (header, or form field for pages)."""
    if request.method in SAFE_METHODS:
        return
    expected = request.session.get("csrf")
    given = request.headers.get("x-csrf-token")
    if given is None and request.headers.get("content-type", "").startswith(
            ("application/x-www-form-urlencoded", "multipart/form-data")):
        given = (await request.form()).get("csrf_token")
    if not csrf_matches(expected, given):
        raise HTTPException(status_code=403, detail="missing or wrong CSRF token; reload the page")


def get_current_user(request: Request, session: SessionDep) -> User:
    user = session_user(request, session)
    if user is None:
        request.session.pop("sid", None)
        if _is_api(request):
            raise HTTPException(status_code=401, detail="log in first", headers={"WWW-Authenticate": "Cookie"})
        raise LoginRequired()
    return user


CurrentUser = Annotated[User, Depends(get_current_user)]


def get_writer(user: CurrentUser, _: Annotated[None, Depends(check_csrf)]) -> User:
    if user.role == Role.reviewer:
        raise HTTPException(status_code=403, detail="read-only reviewers cannot change records")
    return user


WriterUser = Annotated[User, Depends(get_writer)]


def get_admin(user: CurrentUser) -> User:
    if user.role != Role.admin:
        raise HTTPException(status_code=403, detail="only an admin may see this")
    return user


AdminUser = Annotated[User, Depends(get_admin)]


def get_or_404(session: Session, model: type[Row], key: object) -> Row:
    """The row with primary key `key`, or a 404 that names what was missing."""
    row = session.get(model, key)
    if row is None:
        what = getattr(model, "__tablename__", model.__name__.lower())
        raise HTTPException(status_code=404, detail=f"{what} {key} not found")
    return row


def get_live_or_404(session: Session, model: type[Row], key: object) -> Row:
    """Like get_or_404, for a row that belongs to a procedure (track, prompt, job, cloud): a deleted
    procedure's rows are as gone as the procedure, even one a stage wrote while the delete ran."""
    row = get_or_404(session, model, key)
    procedure = session.get(Procedure, row.procedure_id)
    if procedure is None or procedure.deleted_at is not None:
        what = getattr(model, "__tablename__", model.__name__.lower())
        raise HTTPException(status_code=404, detail=f"{what} {key} belongs to a deleted procedure")
    return row


def get_procedure(procedure_id: DbId, session: SessionDep, user: CurrentUser) -> Procedure:
    procedure = get_or_404(session, Procedure, procedure_id)
    if procedure.deleted_at is not None:
        raise HTTPException(status_code=404, detail=f"procedure {procedure_id} was deleted")
    return procedure


ProcedureDep = Annotated[Procedure, Depends(get_procedure)]


def client_of(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def login_or_raise(request: Request, session: SessionDep, email: str, password: str) -> User:
    """The user, or 401 (wrong) / 429 (throttled, with Retry-After)."""
    try:
        user = authenticate(session, email, password, client_of(request), request.cookies)
    except Throttled as exc:
        raise HTTPException(status_code=429, detail="too many failed logins; try again later",
                            headers={"Retry-After": str(exc.retry_after_s)}) from exc
    if user is None:
        raise HTTPException(status_code=401, detail="wrong e-mail or password")
    return user


def remember_device(response: Response, user: User) -> None:
    """Marks the browser as one `user` logs in from, so that strangers' failed guesses on the account
    do not delay this browser's logins (app/services/logins.py)."""
    response.set_cookie(DEVICE_COOKIE.format(user_id=user.id), device_token(user),
                        max_age=int(DEVICE_LIFETIME.total_seconds()), httponly=True, samesite="lax",
                        secure=get_settings().env == "production")
