"""create_app(): FastAPI with routers, static files, templates, the login redirect, the request body
cap (app/api/body_limit.py) and timeout (app/api/body_timeout.py), the security headers
(app/api/security_headers.py), `Allow` on every 405 (app/api/allow.py), and an OpenAPI document that
declares every error (app/api/responses.py)."""

from __future__ import annotations

from pathlib import Path

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.sessions import SessionMiddleware

from app import __version__
from app.api.allow import AllowHeader
from app.api.body_limit import BodyLimit, body_limit_for
from app.api.body_timeout import BodyTimeout
from app.api.deps import LoginRequired, get_current_user
from app.api.responses import contract_openapi
from app.api.routes import (
    admin,
    auth,
    corrections,
    docs,
    frames,
    health,
    identity,
    jobs,
    local3d,
    pages,
    patients,
    procedures,
    prompts,
    proposals,
    record,
    reports,
    topology,
    tracks,
    uploads,
)
from app.api.security_headers import SecurityHeaders, docs_csp
from app.core.config import get_settings

STATIC_DIR = Path(__file__).parent / "static"

def create_app() -> FastAPI:
    settings = get_settings()
    app = FastAPI(title="lesionmap", version=__version__, docs_url=None, redoc_url=None, openapi_url=None)
    app.add_middleware(SessionMiddleware, secret_key=settings.secret_key, session_cookie="lesionmap_session",
                       same_site="lax", https_only=settings.env == "production", max_age=12 * 3600)
    app.add_middleware(AllowHeader)
    # Added last, so outermost: the cap stops a body before anything reads it, and the headers go on
    # every response, the cap's 413 included.
    app.add_middleware(BodyLimit, limit_for=body_limit_for(settings))
    app.add_middleware(BodyTimeout, timeout_s=settings.body_timeout_s)
    app.add_middleware(SecurityHeaders, production=settings.env == "production", docs_policy=docs_csp())

    app.add_exception_handler(RequestValidationError, patients.hide_patient_key)

    @app.exception_handler(LoginRequired)
    async def _to_login(request: Request, exc: LoginRequired) -> RedirectResponse:
        return RedirectResponse(f"/login?next={request.url.path}", status_code=303)

    app.mount("/static/swagger", StaticFiles(directory=docs.SWAGGER_STATIC), name="swagger")
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    # viser's self-contained client, same origin, no websocket: it plays back a .viser file given as
    # ?playbackPath=/api/tracks/N/local3d/cloud.viser (which is behind login).
    app.mount("/viser-client", StaticFiles(directory=local3d.VISER_CLIENT, html=True), name="viser-client")

    # Public: health, login. Everything else requires a user (enforced per router, tested by route walk).
    app.include_router(health.router)
    app.include_router(auth.router)
    app.include_router(pages.router)
    app.include_router(docs.router)
    for router in (procedures.router, uploads.router, jobs.router, frames.router, topology.router,
                   prompts.router, tracks.router, corrections.router, local3d.router, identity.router,
                   proposals.router, record.router, patients.router, reports.router, admin.router):
        app.include_router(router, dependencies=[Depends(get_current_user)])
    app.openapi = lambda: contract_openapi(app)
    return app
