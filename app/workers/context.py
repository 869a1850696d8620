"""A job's stage context: the job row is where progress, cancel and the engine are reported, and the
procedure's store is the database plus its artifact folder."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from sqlmodel import Session, select

from app.core.config import Settings
from app.core.db import session_scope
from app.models import Job, JobStatus, utcnow
from app.stores.database import DatabaseStore

ENDED = (JobStatus.done, JobStatus.failed, JobStatus.cancelled)
# A fanned-out job's progress: this share is its parts' (each part's own progress, an ended part
# counting whole); the join is the rest.
PARTS_SHARE = 0.95


class JobCancelled(Exception):
    pass


class JobLost(Exception):
    """This attempt no longer owns its job: a sweeper took it for dead (its heartbeat was stale) and
    re-queued or failed it. The stage must stop and write nothing more to the job row."""


@dataclass
class JobContext:
    job_id: int
    procedure_id: int
    stage: str
    params: dict[str, Any]
    settings: Settings
    attempt: int = 0
    parent_id: int | None = None  # a part job's: the fanned-out job it is a part of
    # Set by the job's heartbeat thread when the row was taken from this attempt.
    lost: bool = field(default=False, repr=False)
    _last_write: float = field(default=0.0, repr=False)
    _cancel_checked: float = field(default=0.0, repr=False)
    _cancel_seen: bool = field(default=False, repr=False)

    # Stages may report per frame; the row is written at most this often (final reports always).
    MIN_INTERVAL_S = 0.5

    def progress(self, fraction: float, message: str = "") -> None:
        """Record progress and heartbeat; raise JobCancelled when a cancel was requested."""
        if self.lost:
            raise JobLost(f"job {self.job_id} was taken from this attempt")
        fraction = min(max(float(fraction), 0.0), 1.0)
        now = time.monotonic()
        if fraction < 1.0 and now - self._last_write < self.MIN_INTERVAL_S:
            return
        self._last_write = now
        with session_scope() as session:
            job = session.get(Job, self.job_id)
            if job.status != JobStatus.running or job.attempts != self.attempt:
                self.lost = True
                raise JobLost(f"job {self.job_id} was taken from this attempt")
            job.progress = fraction
            if message:
                job.message = message[:500]
            job.heartbeat_at = utcnow()
            cancelled = job.cancel_requested
            if self.parent_id is not None:
                update_parts_progress(session, self.parent_id)
        if cancelled:
            raise JobCancelled(f"job {self.job_id} was cancelled")

    def cancelled(self) -> bool:
        """Whether a cancel was requested (read at most every MIN_INTERVAL_S; pipelines poll per frame).
        A lost attempt reads as cancelled too, so that pipelines stop at their next poll."""
        if self.lost:
            return True
        now = time.monotonic()
        if not self._cancel_seen and now - self._cancel_checked >= self.MIN_INTERVAL_S:
            self._cancel_checked = now
            with session_scope(write=False) as session:
                self._cancel_seen = bool(session.get(Job, self.job_id).cancel_requested)
        return self._cancel_seen

    def check_cancel(self) -> None:
        if self.cancelled():
            raise JobCancelled(f"job {self.job_id} was cancelled")

    def set_engine(self, name: str, version: str) -> None:
        with session_scope() as session:
            job = session.get(Job, self.job_id)
            job.engine_name, job.engine_version = name, version

    @cached_property
    def store(self) -> DatabaseStore:
        return DatabaseStore(self.settings, self.procedure_id)

    def store_of(self, procedure_id: int) -> DatabaseStore:
        return DatabaseStore(self.settings, procedure_id)

    def part_keys(self) -> list[int]:
        with session_scope(write=False) as session:
            return list(session.exec(select(Job.id).where(Job.parent_id == self.job_id).order_by(Job.id)).all())


def update_parts_progress(session: Session, parent_id: int) -> list[tuple[JobStatus, float, str | None]]:
    """A waiting job's progress and message from its parts; returns each part's (status, progress,
    error), oldest first."""
    parent = session.get(Job, parent_id)
    parts = [tuple(row) for row in session.exec(select(Job.status, Job.progress, Job.error)
                                                .where(Job.parent_id == parent_id).order_by(Job.id)).all()]
    if parent is None or parent.status != JobStatus.waiting or not parts:
        return parts
    done = sum(status == JobStatus.done for status, _, _ in parts)
    parent.progress = PARTS_SHARE * sum(1.0 if status in ENDED else progress for status, progress, _ in parts) / len(parts)
    parent.message = f"{done} of {len(parts)} part jobs done"
    session.add(parent)
    return parts

