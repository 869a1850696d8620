"""Server-rendered pages. Data comes from the JSON API in the browser; pages stay thin."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Form, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse
from pydantic import AfterValidator

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, check_csrf, login_or_raise, remember_device
from app.core.config import get_settings
from app.core.fields import NAME_MAX, PASSWORD_MAX, no_control
from app.core.security import csrf_matches, new_csrf_token
from app.core.templating import templates
from app.media.frame_pack import is_complete, pack_folder
from app.services.artifacts import frame_cache
from app.services.logins import end_session, start_session

router = APIRouter(include_in_schema=False)


def _safe_next(target: str | None) -> str:
    if not target or not target.startswith("/") or target.startswith("//"):
        return "/"
    try:
        return no_control(target)
    except ValueError:
        return "/"


@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next: str | None = None) -> HTMLResponse:
    request.session.setdefault("csrf", new_csrf_token())
    return templates.TemplateResponse(request, "login.html", {"next": _safe_next(next), "error": None})


@router.post("/login", response_class=HTMLResponse)
def login_form(request: Request, session: SessionDep, email: Annotated[str, Form(), AfterValidator(no_control)],
               password: Annotated[str, Form(), AfterValidator(no_control)],
               csrf_token: Annotated[str, Form(), AfterValidator(no_control)] = "",
               next: Annotated[str, Form()] = "/"):
    if not csrf_matches(request.session.get("csrf"), csrf_token):
        request.session["csrf"] = new_csrf_token()
        return templates.TemplateResponse(request, "login.html", {"next": _safe_next(next),
                                          "error": "The form expired; please try again."}, status_code=403)
    try:
        # Cut before hashing; one character past the cap still fails, as no stored password is that long.
        user = login_or_raise(request, session, email[:NAME_MAX], password[:PASSWORD_MAX + 1])
    except HTTPException as exc:
        words = "Too many failed logins; try again later." if exc.status_code == 429 else "Wrong e-mail or password."
        return templates.TemplateResponse(request, "login.html", {"next": _safe_next(next), "error": words},
                                          status_code=exc.status_code, headers=exc.headers)
    start_session(request, session, user)
    response = RedirectResponse(_safe_next(next), status_code=303)
    remember_device(response, user)
    return response


@router.post("/logout", dependencies=[Depends(check_csrf)])
def logout_form(request: Request, session: SessionDep, user: CurrentUser) -> RedirectResponse:
    end_session(request, session)
    return RedirectResponse("/login", status_code=303)


@router.get("/", response_class=HTMLResponse)
def procedures_page(request: Request, user: CurrentUser) -> HTMLResponse:
    return templates.TemplateResponse(request, "procedures.html", {"user": user})


def _procedure_page(request: Request, template: str, page: str, procedure, user) -> HTMLResponse:
    packed = is_complete(pack_folder(frame_cache(get_settings(), procedure)))
    return templates.TemplateResponse(request, template, {"user": user, "procedure": procedure, "page": page,
                                                          "writable": user.role != "reviewer",
                                                          "frames_packed": packed})


@router.get("/procedures/{procedure_id}", response_class=HTMLResponse)
def procedure_page(request: Request, procedure: ProcedureDep, user: CurrentUser) -> HTMLResponse:
    """The viewer: frame, boxes, node timeline, track lanes, 3D panel."""
    return _procedure_page(request, "procedure.html", "viewer", procedure, user)


@router.get("/procedures/{procedure_id}/review", response_class=HTMLResponse)
def review_page(request: Request, procedure: ProcedureDep, user: CurrentUser) -> HTMLResponse:
    return _procedure_page(request, "review.html", "review", procedure, user)


@router.get("/procedures/{procedure_id}/lesions", response_class=HTMLResponse)
def lesions_page(request: Request, procedure: ProcedureDep, user: CurrentUser) -> HTMLResponse:
    return _procedure_page(request, "lesions.html", "lesions", procedure, user)


@router.get("/procedures/{procedure_id}/reports", response_class=HTMLResponse)
def reports_page(request: Request, procedure: ProcedureDep, user: CurrentUser) -> HTMLResponse:
    return _procedure_page(request, "reports.html", "reports", procedure, user)


@router.get("/procedures/{procedure_id}/patient", response_class=HTMLResponse)
def patient_page(request: Request, procedure: ProcedureDep, user: CurrentUser) -> HTMLResponse:
    """The procedure's patient: give the key, or see every examination of the patient as one history."""
    return _procedure_page(request, "patient.html", "patient", procedure, user)
