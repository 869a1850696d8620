"""JSON login/logout: the same cookie session the pages use."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request
from pydantic import BaseModel
from sqlmodel import select

from app.api.deps import CurrentUser, SessionDep, check_csrf
from app.models import AuditEvent, User, UserPublic
from app.security import new_csrf_token, verify_password

router = APIRouter(prefix="/api", tags=["auth"])


class LoginBody(BaseModel):
    email: str
    password: str


class Me(BaseModel):
    user: UserPublic
    csrf_token: str


def authenticate(session: SessionDep, email: str, password: str) -> User | None:
    user = session.exec(select(User).where(User.email == email.strip().lower())).first()
    if not verify_password(password, user.hashed_password if user else None) or not user.is_active:
        return None
    return user


def start_session(request: Request, session: SessionDep, user: User) -> str:
    request.session.clear()
    request.session["user_id"] = user.id
    request.session["csrf"] = token = new_csrf_token()
    session.add(AuditEvent(user_id=user.id, action="login", target_type="user", target_id=user.id))
    session.commit()
    return token


@router.post("/login", response_model=Me)
def login(body: LoginBody, request: Request, session: SessionDep) -> Me:
    user = authenticate(session, body.email, body.password)
    if user is None:
        raise HTTPException(status_code=401, detail="wrong e-mail or password")
    token = start_session(request, session, user)
    return Me(user=UserPublic.model_validate(user), csrf_token=token)


@router.post("/logout", dependencies=[Depends(check_csrf)])
def logout(request: Request, user: CurrentUser) -> dict[str, bool]:
    request.session.clear()
    return {"ok": True}


@router.get("/me", response_model=Me)
def read_me(request: Request, user: CurrentUser) -> Me:
    return Me(user=UserPublic.model_validate(user), csrf_token=request.session.get("csrf", ""))
