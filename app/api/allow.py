"""A 405 names every method its path answers in `Allow` (OPTIONS included, which no route serves).
Starlette's names only the methods of the first route whose path matched, so a path served by two
routes (GET and DELETE of a procedure) advertised one of them."""

from __future__ import annotations

import re

from fastapi.routing import iter_route_contexts
from starlette.routing import Route
from starlette.types import ASGIApp, Message, Receive, Scope, Send


class AllowHeader:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._table: list[tuple[re.Pattern[str], set[str]]] | None = None

    def _allowed(self, scope: Scope) -> list[str]:
        if self._table is None:
            self._table = [(c.path_regex, set(c.methods)) for c in iter_route_contexts(scope["app"].routes)
                           if isinstance(c.route, Route) and c.methods]
        methods = set().union(*(m for rx, m in self._table if rx.match(scope["path"])))
        return sorted(methods)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def sending(message: Message) -> None:
            if message["type"] == "http.response.start" and message["status"] == 405:
                allowed = self._allowed(scope)
                if allowed:
                    headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != b"allow"]
                    message = {**message, "headers": [*headers, (b"allow", ", ".join(allowed).encode())]}
            await send(message)

        await self.app(scope, receive, sending)
