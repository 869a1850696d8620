"""The security headers every response carries: CSP per kind of page, nosniff, framing, referrer and
caching; HSTS in production."""

from __future__ import annotations

import base64
import hashlib
import re

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.routes import docs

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
