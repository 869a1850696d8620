"""A cap on request bodies: 413 before the app reads more than the cap. Video uploads stream to disk
under their own cap (LESIONMAP_UPLOAD_MAX_BYTES); VOC imports have a larger one."""

from __future__ import annotations

import json
import re
from collections.abc import Callable

from fastapi import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.config import Settings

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
                return await reply(send, 400, "Content-Length is not a number")
            if too_large:
                return await reply(send, 413, BodyTooLarge(limit).detail)
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        await answer_body_errors(self.app, scope, counted, send, BodyTooLarge)


async def answer_body_errors(app: ASGIApp, scope: Scope, receive: Receive, send: Send,
                             error: type[HTTPException]) -> None:
    """Run the app on a `receive` that may raise `error` while the body is read, and answer it with its
    status; once the app has begun its own response, the error goes on up instead."""
    started = False

    async def watched(message: Message) -> None:
        nonlocal started
        started = started or message["type"] == "http.response.start"
        await send(message)

    try:
        await app(scope, receive, watched)
    except error as exc:
        if started:
            raise
        await reply(send, exc.status_code, exc.detail)


async def reply(send: Send, status: int, detail: str) -> None:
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
