"""The Jinja2 environment shared by every page."""

from __future__ import annotations

from pathlib import Path

from fastapi import Request
from fastapi.templating import Jinja2Templates

from app import __version__

templates = Jinja2Templates(directory=str(Path(__file__).parent.parent / "templates"))


def _globals(request: Request) -> dict:
    return {"csrf_token": request.session.get("csrf", ""), "version": __version__}


templates.context_processors.append(_globals)
