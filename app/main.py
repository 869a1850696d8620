"""create_app(): FastAPI with routers, static files, templates and the login redirect; the request
body cap and the security headers every response carries."""

from __future__ import annotations

import base64
import hashlib
import json
import re
from collections.abc import Callable
from pathlib import Path

from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.responses import RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.sessions import SessionMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app import __version__
from app.api.deps import LoginRequired, get_current_user
from app.api.routes import (
    admin,
    auth,
    docs,
    frames,
    health,
    identity,
    jobs,
    local3d,
    pages,
    procedures,
    prompts,
    record,
    reports,
    topology,
    tracks,
    uploads,
)
from app.config import Settings, get_settings

STATIC_DIR = Path(__file__).parent / "static"

# The video upload routes stream to disk under their own cap (LESIONMAP_UPLOAD_MAX_BYTES).
_UPLOAD_ROUTES = [("POST", re.compile(r"/api/procedures/?")), ("PUT", re.compile(r"/api/uploads/[^/]+/?"))]
_IMPORT_ROUTES = [("POST", re.compile(r"/api/procedures/[^/]+/prompts/voc/?"))]


class BodyTooLarge(HTTPException):
    """Raised from `receive`: FastAPI passes an HTTPException from reading the body through unchanged."""

    def __init__(self, limit: int) -> None:
        super().__init__(status_code=413, detail=f"the request body is over the limit of {limit} bytes")


class BodyLimit:
    """413 for a request body over its cap: at once from Content-Length, else (chunked, or a lying
    header) as soon as the bytes read pass it, so the app never holds more than the cap."""

    def __init__(self, app: ASGIApp, limit_for: Callable[[str, str], int | None]) -> None:
        self.app, self.limit_for = app, limit_for

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.limit_for(scope["method"], scope["path"])
        if limit is None:
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None:
            try:
                too_large = int(declared) > limit
            except ValueError:
                return await _reply(send, 400, "Content-Length is not a number")
            if too_large:
                return await _reply(send, 413, BodyTooLarge(limit).detail)
        received, started = 0, False

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        async def watched(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, watched)
        except BodyTooLarge as exc:
            if started:
                raise
            await _reply(send, 413, exc.detail)


async def _reply(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


def body_limit_for(settings: Settings) -> Callable[[str, str], int | None]:
    def limit_for(method: str, path: str) -> int | None:
        if any(method == m and rx.fullmatch(path) for m, rx in _UPLOAD_ROUTES):
            return None
        if any(method == m and rx.fullmatch(path) for m, rx in _IMPORT_ROUTES):
            return settings.import_max_bytes
        return settings.body_max_bytes
    return limit_for


# --- security headers ------------------------------------------------------------------------------

# Pages are templates with external module scripts and stylesheets only; the JS sets style attributes
# (lane positions), hence style-src-attr. Frames, video and clouds come from the API, same origin; the
# 3D panel is an iframe of /viser-client.
APP_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; style-src-attr 'unsafe-inline'; "
           "img-src 'self' data: blob:; media-src 'self' blob:; connect-src 'self'; font-src 'self'; "
           "frame-src 'self'; worker-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
           "frame-ancestors 'none'")
# viser's client is one self-contained HTML file: an inline script that unpacks its code and styles
# with a WebAssembly zstd decoder and inserts them as inline <script>/<style>. It is framed by our
# own pages only and talks to nothing but this origin (it plays back a .viser file from the API).
# eval stays refused: only its Gaussian-splat sorter wants it (embind), and we draw no splats.
VISER_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
             "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
             "connect-src 'self' data: blob:; worker-src 'self' blob:; object-src 'none'; base-uri 'none'; "
             "form-action 'none'; frame-ancestors 'self'")


def _inline_script_hashes(html: bytes) -> list[str]:
    scripts = re.findall(rb"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", html, flags=re.S)
    return [f"'sha256-{base64.b64encode(hashlib.sha256(s).digest()).decode()}'" for s in scripts if s.strip()]


def docs_csp() -> str:
    """Swagger UI's page starts it from one inline script: allowed by its hash, nothing else inline."""
    hashes = " ".join(_inline_script_hashes(docs.read_docs(user=None).body))
    return (f"default-src 'self'; script-src 'self' {hashes}; style-src 'self' 'unsafe-inline'; "
            "img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; "
            "form-action 'self'; frame-ancestors 'none'")


# Static assets are the same for everyone and hold no patient data: those may be cached.
_PUBLIC_ASSETS = ("/static/", "/viser-client/")


class SecurityHeaders:
    """CSP, nosniff, framing, referrer and caching headers on every response; HSTS in production.
    Every API response, page, frame and video is patient data: `Cache-Control: no-store`."""

    def __init__(self, app: ASGIApp, production: bool, docs_policy: str) -> None:
        self.app, self.production, self.docs_policy = app, production, docs_policy

    def _headers(self, path: str) -> list[tuple[bytes, bytes]]:
        viser = path == "/viser-client" or path.startswith("/viser-client/")
        csp = VISER_CSP if viser else self.docs_policy if path == "/docs" else APP_CSP
        headers = [("content-security-policy", csp), ("x-content-type-options", "nosniff"),
                   ("x-frame-options", "SAMEORIGIN" if viser else "DENY"), ("referrer-policy", "no-referrer"),
                   ("cross-origin-opener-policy", "same-origin")]
        if not path.startswith(_PUBLIC_ASSETS):
            headers.append(("cache-control", "no-store"))
        if self.production:
            headers.append(("strict-transport-security", "max-age=31536000; includeSubDomains"))
        return [(k.encode(), v.encode()) for k, v in headers]

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        ours = self._headers(scope["path"])
        names = {k for k, _ in ours}

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                kept = [(k, v) for k, v in message.get("headers", []) if k.lower() not in names]
                message = {**message, "headers": kept + ours}
            await send(message)

        await self.app(scope, receive, with_headers)


def create_app() -> FastAPI:
    settings = get_settings()
    app = FastAPI(title="lesionmap", version=__version__, docs_url=None, redoc_url=None, openapi_url=None)
    app.add_middleware(SessionMiddleware, secret_key=settings.secret_key, session_cookie="lesionmap_session",
                       same_site="lax", https_only=settings.env == "production", max_age=12 * 3600)
    # Added last, so outermost: the cap stops a body before anything reads it, and the headers go on
    # every response, the cap's 413 included.
    app.add_middleware(BodyLimit, limit_for=body_limit_for(settings))
    app.add_middleware(SecurityHeaders, production=settings.env == "production", docs_policy=docs_csp())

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
    for router in (procedures.router, uploads.router, jobs.router, frames.router, topology.router, prompts.router, tracks.router,
                   local3d.router, identity.router, record.router, reports.router, admin.router):
        app.include_router(router, dependencies=[Depends(get_current_user)])
    return app
