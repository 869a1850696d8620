"""Runs one Job row: the only code that moves a job between states."""

from __future__ import annotations

import logging
import traceback
from datetime import timedelta
from typing import Any

from sqlmodel import Session, select

from app.config import get_settings
from app.db import session_scope
from app.models import Job, JobStatus, utcnow
from app.workers.context import JobCancelled, StageContext, StageNotImplemented
from app.workers.stages import STAGES

log = logging.getLogger("lesionmap.worker")


def enqueue(session: Session, procedure_id: int, stage: str, params: dict[str, Any] | None = None) -> Job:
    """Create the Job row, commit it, then hand its id to the queue."""
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}")
    job = Job(procedure_id=procedure_id, stage=stage, params=params or {},
              max_attempts=get_settings().job_max_attempts)
    session.add(job)
    session.flush()
    job_id = job.id
    # Commit and dispatch with no attribute access in between: a refresh would open a new write
    # transaction, and in immediate mode the job runs inside dispatch() and needs that lock.
    session.commit()
    dispatch(job_id)
    return job


def dispatch(job_id: int) -> None:
    from app.workers.tasks import run_job

    run_job(job_id)


def _start(job_id: int) -> StageContext | None:
    with session_scope() as session:
        job = session.get(Job, job_id)
        if job is None or job.status != JobStatus.queued:
            return None  # already handled: a duplicate delivery must not run a stage twice
        if job.cancel_requested:
            job.status, job.finished_at = JobStatus.cancelled, utcnow()
            return None
        job.status, job.attempts = JobStatus.running, job.attempts + 1
        job.started_at = job.heartbeat_at = utcnow()
        job.error = None
        return StageContext(job.id, job.procedure_id, job.stage, dict(job.params), get_settings())


def _finish(job_id: int, status: JobStatus, error: str | None = None, message: str | None = None) -> Job:
    with session_scope() as session:
        job = session.get(Job, job_id)
        job.status, job.finished_at, job.error = status, utcnow(), error
        if status == JobStatus.done:
            job.progress = 1.0
        if message:
            job.message = message[:500]
        session.flush()
        session.expunge(job)
        return job


def execute_job(job_id: int) -> None:
    ctx = _start(job_id)
    if ctx is None:
        return
    stage = STAGES[ctx.stage]
    try:
        stage.run(ctx)
    except JobCancelled:
        _finish(job_id, JobStatus.cancelled, message="cancelled")
        return
    except StageNotImplemented as exc:
        _fail(ctx, stage, str(exc), retry=False)
        return
    except Exception as exc:  # noqa: BLE001 - any stage error is recorded on the job, never lost
        if _cancel_requested(job_id):
            # Pipelines poll ctx.cancelled and raise their own "cancelled" errors.
            _finish(job_id, JobStatus.cancelled, message="cancelled")
            return
        log.exception("job %s (%s) failed", job_id, ctx.stage)
        detail = f"{exc.__class__.__name__}: {exc}\n" + "".join(traceback.format_exc(limit=8))
        _fail(ctx, stage, detail[-4000:], retry=True)
        return
    _finish(job_id, JobStatus.done)
    if stage.then:
        with session_scope() as session:
            for name, params in stage.then(ctx):
                enqueue(session, ctx.procedure_id, name, params)


def _cancel_requested(job_id: int) -> bool:
    with session_scope(write=False) as session:
        return bool(session.get(Job, job_id).cancel_requested)


def _fail(ctx: StageContext, stage: Any, error: str, retry: bool) -> None:
    with session_scope() as session:
        job = session.get(Job, ctx.job_id)
        again = retry and job.attempts < job.max_attempts and not job.cancel_requested
        job.error = error
        job.status = JobStatus.queued if again else JobStatus.failed
        job.message = "retrying after an error" if again else "failed"
        job.finished_at = None if again else utcnow()
    if again:
        dispatch(ctx.job_id)
    elif stage.on_failure:
        stage.on_failure(ctx, error)


def request_cancel(session: Session, job: Job) -> Job:
    """Queued jobs are cancelled at once; running ones stop at their next progress report."""
    job.cancel_requested = True
    if job.status == JobStatus.queued:
        job.status, job.finished_at, job.message = JobStatus.cancelled, utcnow(), "cancelled"
    session.add(job)
    session.commit()
    session.refresh(job)
    return job


def retry(session: Session, job: Job) -> Job:
    """A new attempt of a failed or cancelled job (same row, attempts keep counting)."""
    if job.status not in (JobStatus.failed, JobStatus.cancelled):
        raise ValueError(f"only failed or cancelled jobs can be retried (this one is {job.status})")
    job.status, job.cancel_requested, job.error = JobStatus.queued, False, None
    job.progress, job.message, job.finished_at = 0.0, "queued for retry", None
    job.max_attempts = max(job.max_attempts, job.attempts + 1)
    session.add(job)
    job_id = job.id
    session.commit()
    dispatch(job_id)
    session.refresh(job)
    return job


def requeue_stale(stale_after: timedelta = timedelta(minutes=10)) -> int:
    """Jobs left `running` by a worker that died: queue them again (the attempt still counts)."""
    cutoff = utcnow() - stale_after
    with session_scope() as session:
        stale = session.exec(select(Job).where(Job.status == JobStatus.running, Job.heartbeat_at < cutoff)).all()
        ids = []
        for job in stale:
            job.status, job.message = JobStatus.queued, "re-queued: its worker stopped"
            ids.append(job.id)
    for job_id in ids:
        dispatch(job_id)
    return len(ids)
