"""Every answer a route gives, in /openapi.json, with one error model (`ErrorResponse`) for all errors.

The codes that a route's dependencies and parameters bring are added for it here, so that no route can
forget one: 401 where a user is needed, 403 behind the CSRF check or the admin check, 404 where a path
names a row or a file, 422 where anything is validated, 400, 408 and 413 where a body is read. Codes
that only a route's own logic answers (409 for a conflict, 400 for a bad Content-Range, 416, 429, ...)
the route names itself with `responses=errors(...)`. tests/api/test_openapi.py checks that every
declared error uses the model; tests/api/test_fuzz.py that no answer has a code its operation does not
declare."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from fastapi import FastAPI
from fastapi.dependencies.models import Dependant
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute, iter_route_contexts

from app.api.deps import check_csrf, get_admin, get_current_user
from app.api.schemas import ErrorResponse

WHY = {
    400: "the request is malformed: a body that cannot be parsed as its media type (JSON that is not "
         "UTF-8, a broken multipart body), a bad header, or a body cut off or longer than it said",
    401: "not logged in (or the session ended)",
    403: "the CSRF token is missing or wrong, or the user's role may not do this",
    404: "what the path names does not exist, or was deleted",
    408: "the request body stopped arriving (nothing for LESIONMAP_BODY_TIMEOUT_S); the connection is closed",
    409: "the request conflicts with the current state (something already running, done or changed)",
    413: "the request body, or the file it declares, is over its limit",
    416: "the byte range lies outside the file",
    422: "the request fails validation; `detail` says which field and why",
    429: "too many failed logins; wait for `Retry-After` seconds",
    507: "the server has no room for the file",
}
_BODY_METHODS = {"POST", "PUT", "PATCH", "DELETE"}
_SCHEMA_REF = {"$ref": "#/components/schemas/ErrorResponse"}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """`responses=` for the error codes a route's own logic answers."""
    return {code: {"model": ErrorResponse, "description": WHY[code]} for code in codes}


def _subs(dependant: Dependant) -> Iterator[Dependant]:
    for sub in dependant.dependencies:
        yield sub
        yield from _subs(sub)


def _has_params(dependant: Dependant) -> bool:
    return any(d.path_params or d.query_params or d.header_params or d.cookie_params or d.body_params
               for d in (dependant, *_subs(dependant)))


def implied_errors(dependant: Dependant, method: str) -> set[int]:
    """The error codes a route answers through its dependencies, parameters and the body cap."""
    calls = {sub.call for sub in _subs(dependant)}
    codes = set()
    if get_current_user in calls:
        codes.add(401)
    if check_csrf in calls or get_admin in calls:
        codes.add(403)
    if any(d.path_params for d in (dependant, *_subs(dependant))):
        codes.add(404)
    if _has_params(dependant):
        codes.add(422)
    if any(d.body_params for d in (dependant, *_subs(dependant))):
        codes.add(400)  # FastAPI's answer to a body it cannot parse
    if method in _BODY_METHODS:
        codes |= {408, 413}  # app/api/body_timeout.py and body_limit.py, around the route
    return codes


def _error(code: int) -> dict[str, Any]:
    return {"description": WHY[code], "content": {"application/json": {"schema": _SCHEMA_REF}}}


def contract_openapi(app: FastAPI) -> dict[str, Any]:
    """The app's OpenAPI document with every route's error codes declared (cached, as FastAPI does)."""
    if app.openapi_schema:
        return app.openapi_schema
    spec = get_openapi(title=app.title, version=app.version, routes=app.routes)
    schemas = spec.setdefault("components", {}).setdefault("schemas", {})
    model = ErrorResponse.model_json_schema(ref_template="#/components/schemas/{model}")
    schemas.update(model.pop("$defs", {}))
    schemas["ErrorResponse"] = model
    for context in iter_route_contexts(app.routes):
        if not isinstance(context.route, APIRoute) or not context.route.include_in_schema:
            continue
        for method in context.methods:
            operation = spec["paths"][context.path_format].get(method.lower())
            if operation is None:
                continue
            responses = operation["responses"]
            for code in sorted(implied_errors(context.dependant, method)):
                # Replaces FastAPI's own 422, whose `detail` could only be a list.
                if code == 422 or str(code) not in responses:
                    responses[str(code)] = _error(code)
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    app.openapi_schema = spec
    return spec
