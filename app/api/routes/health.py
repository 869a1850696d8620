"""Liveness, database reachability, and the state of the job queue and its workers; public.

It answers 200 whenever the web app and its database answer (a probe of this process); a dead worker
or a stranded job shows as `status: degraded` with the reasons in `problems`. Counts and ages only:
no procedure, job or patient is named."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import text

from app import __version__
from app.api.deps import SessionDep
from app.api.schemas import Health
from app.core.config import get_settings
from app.workers.monitor import queue_health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
def read_health(session: SessionDep) -> Health:
    session.exec(text("SELECT 1"))
    state = queue_health(session, get_settings().queue_backend)
    return Health.model_validate({"status": "degraded" if state["problems"] else "ok", "version": __version__,
                                  **state})
