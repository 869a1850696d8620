"""JSON login, logout and password change: the same server-side sessions the pages use."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from pydantic import BaseModel

from app.api.deps import CurrentUser, SessionDep, check_csrf, login_or_raise, remember_device
from app.api.responses import errors
from app.api.schemas import Me, Ok
from app.core.fields import PASSWORD_MAX, Email, Password, Text
from app.models import UserPublic
from app.services.logins import change_password, end_session, start_session

router = APIRouter(prefix="/api", tags=["auth"])


class LoginBody(BaseModel):
    email: Email
    password: Password


class PasswordChange(BaseModel):
    current_password: Password
    new_password: Text(PASSWORD_MAX, min_length=8)


@router.post("/login", response_model=Me, responses=errors(401, 429))
def login(body: LoginBody, request: Request, response: Response, session: SessionDep) -> Me:
    user = login_or_raise(request, session, body.email, body.password)
    token = start_session(request, session, user)
    remember_device(response, user)
    return Me(user=UserPublic.model_validate(user), csrf_token=token)


@router.post("/logout", response_model=Ok, dependencies=[Depends(check_csrf)])
def logout(request: Request, session: SessionDep, user: CurrentUser) -> Ok:
    end_session(request, session)
    return Ok(ok=True)


@router.post("/me/password", response_model=Me, dependencies=[Depends(check_csrf)])
def set_password(body: PasswordChange, request: Request, response: Response, session: SessionDep,
                 user: CurrentUser) -> Me:
    """Every other session of the user ends, and every device cookie (it is signed with the password);
    this one continues under a new cookie and CSRF token, and stays a known device."""
    token = change_password(request, session, user, body.current_password, body.new_password)
    if token is None:
        raise HTTPException(status_code=403, detail="the current password is wrong")
    remember_device(response, user)
    return Me(user=UserPublic.model_validate(user), csrf_token=token)


@router.get("/me", response_model=Me)
def read_me(request: Request, user: CurrentUser) -> Me:
    return Me(user=UserPublic.model_validate(user), csrf_token=request.session.get("csrf", ""))
