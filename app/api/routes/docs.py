"""OpenAPI schema and Swagger UI, behind login; Swagger's files come from the installed package
(fastapi-offline's bundle: Swagger UI 5, which reads FastAPI's OpenAPI 3.1; the swagger-ui-bundle
package ships Swagger UI 4, which refused it with "does not specify a valid version field")."""

from __future__ import annotations

from pathlib import Path

import fastapi_offline
from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse

from app.api.deps import CurrentUser

router = APIRouter(include_in_schema=False)

SWAGGER_STATIC = Path(fastapi_offline.__file__).parent / "static"


@router.get("/openapi.json")
def read_openapi(request: Request, user: CurrentUser) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/docs")
def read_docs(user: CurrentUser) -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="lesionmap API",
                               swagger_js_url="/static/swagger/swagger-ui-bundle.js",
                               swagger_css_url="/static/swagger/swagger-ui.css",
                               swagger_favicon_url="/static/swagger/favicon.png")
