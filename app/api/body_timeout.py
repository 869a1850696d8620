"""A bound on how long a request body may stall: 408 and a closed connection when no part of it arrives
for `body_timeout_s`. Uvicorn bounds idle keep-alive connections only; a client that sent its headers and
half a body and went quiet held its connection, and an upload's temporary file, forever."""

from __future__ import annotations

import anyio
from fastapi import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.body_limit import answer_body_errors


class BodyStalled(HTTPException):
    """Raised from `receive`, like BodyTooLarge: a route that reads the body answers it as it is; one
    that streams it (an upload) cleans up on the way out as for any error."""

    def __init__(self, timeout_s: float) -> None:
        super().__init__(status_code=408, headers={"Connection": "close"},
                         detail=f"the request body stopped arriving: nothing for {timeout_s:g} s")


class BodyTimeout:
    def __init__(self, app: ASGIApp, timeout_s: float) -> None:
        self.app, self.timeout_s = app, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        complete = False

        async def bounded() -> Message:
            nonlocal complete
            if complete:  # after the body, receive() waits for a disconnect, as long as a response streams
                return await receive()
            try:
                with anyio.fail_after(self.timeout_s):
                    message = await receive()
            except TimeoutError:
                raise BodyStalled(self.timeout_s) from None
            complete = message["type"] != "http.request" or not message.get("more_body", False)
            return message

        await answer_body_errors(self.app, scope, bounded, send, BodyStalled)
