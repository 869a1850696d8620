"""What a stage gets: ids, parameters, settings, and progress / cancel / engine reporting."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.config import Settings
from app.db import session_scope
from app.models import Job, Procedure, utcnow


class JobCancelled(Exception):
    pass


class StageNotImplemented(Exception):
    """A stage whose issue has not landed; fails the job at once, without retry."""


@dataclass
class StageContext:
    job_id: int
    procedure_id: int
    stage: str
    params: dict[str, Any]
    settings: Settings
    _last_progress: float = field(default=-1.0, repr=False)

    def progress(self, fraction: float, message: str = "") -> None:
        """Record progress and heartbeat; raise JobCancelled when a cancel was requested."""
        fraction = min(max(float(fraction), 0.0), 1.0)
        with session_scope() as session:
            job = session.get(Job, self.job_id)
            job.progress = fraction
            if message:
                job.message = message[:500]
            job.heartbeat_at = utcnow()
            cancelled = job.cancel_requested
        self._last_progress = fraction
        if cancelled:
            raise JobCancelled(f"job {self.job_id} was cancelled")

    def cancelled(self) -> bool:
        with session_scope(write=False) as session:
            return bool(session.get(Job, self.job_id).cancel_requested)

    def check_cancel(self) -> None:
        if self.cancelled():
            raise JobCancelled(f"job {self.job_id} was cancelled")

    def set_engine(self, name: str, version: str) -> None:
        with session_scope() as session:
            job = session.get(Job, self.job_id)
            job.engine_name, job.engine_version = name, version

    def procedure(self) -> Procedure:
        with session_scope(write=False) as session:
            return session.get(Procedure, self.procedure_id)

    def video_path(self) -> Path:
        return self.settings.data_dir / self.procedure().video_file

    def artifacts(self) -> Path:
        """This procedure's artifact directory (created)."""
        path = self.settings.artifacts_dir / str(self.procedure_id)
        path.mkdir(parents=True, exist_ok=True)
        return path
