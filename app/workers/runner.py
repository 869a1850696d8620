"""Runs one Job row: the only code that moves a job between states."""

from __future__ import annotations

import logging
import re
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlmodel import Session, select

from app.config import get_settings
from app.db import session_scope
from app.models import Job, JobStatus, utcnow
from app.workers.context import JobCancelled, JobLost, StageContext, StageNotImplemented
from app.workers.heartbeat import HEARTBEAT_INTERVAL_S, JobHeartbeat, owner_is_dead, read_owner
from app.workers.stages import STAGES

log = logging.getLogger("lesionmap.worker")

# A running job whose heartbeat is older than this is taken for dead: six missed beats, so a busy
# database or a loaded machine does not re-queue live work, and a killed worker is found within a
# minute (cutoff plus one sweep). A setting would be better (LESIONMAP_JOB_STALE_AFTER_S).
STALE_AFTER = timedelta(seconds=6 * HEARTBEAT_INTERVAL_S)
# How often a worker sweeps for stale jobs (and stamps its own liveness).
SWEEP_INTERVAL_S = HEARTBEAT_INTERVAL_S
ERROR_MAX_CHARS = 300

# A directory part of an absolute path (POSIX or Windows): error messages keep only the file name.
_SERVER_PATH = re.compile(r"""(?<![\w./\\])(?:[A-Za-z]:)?[/\\](?:[^\s'"/\\<>|:]+[/\\])+""")


def _one_line(text: str) -> str:
    line = next((part.strip() for part in text.splitlines() if part.strip()), "")
    return _SERVER_PATH.sub("", line)


def public_error(exc: BaseException) -> str:
    """What users see of a failure: the exception class and the first line of its message, without
    server paths. The traceback goes to the log only."""
    text = _one_line(str(exc))
    return (f"{exc.__class__.__name__}: {text}" if text else exc.__class__.__name__)[:ERROR_MAX_CHARS]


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
        return StageContext(job.id, job.procedure_id, job.stage, dict(job.params), get_settings(),
                            attempt=job.attempts)


def _owned(job: Job | None, ctx: StageContext) -> bool:
    """Whether the row is still this attempt's: a sweeper may have re-queued it (this process looked
    dead), and then a late result must not overwrite the new attempt's state."""
    if job is not None and job.status == JobStatus.running and job.attempts == ctx.attempt:
        return True
    log.warning("job %s attempt %s no longer owns its row; its outcome is dropped", ctx.job_id, ctx.attempt)
    return False


def _finish(ctx: StageContext, status: JobStatus, message: str | None = None) -> bool:
    with session_scope() as session:
        job = session.get(Job, ctx.job_id)
        if not _owned(job, ctx):
            return False
        job.status, job.finished_at, job.error = status, utcnow(), None
        if status == JobStatus.done:
            job.progress = 1.0
        if message:
            job.message = message[:500]
        return True


def execute_job(job_id: int) -> None:
    ctx = _start(job_id)
    if ctx is None:
        return
    stage = STAGES[ctx.stage]
    with JobHeartbeat(ctx):
        try:
            stage.run(ctx)
            error = None
        except Exception as exc:  # noqa: BLE001 - any stage error is recorded on the job, never lost
            error = exc
    if ctx.lost:
        return  # the sweeper re-queued or failed the job: that attempt's state wins
    if isinstance(error, JobLost):
        return
    if isinstance(error, JobCancelled):
        _finish(ctx, JobStatus.cancelled, message="cancelled")
        return
    if isinstance(error, StageNotImplemented):
        _fail(ctx, stage, _one_line(str(error))[:ERROR_MAX_CHARS], retry=False)
        return
    if error is not None:
        if _cancel_requested(job_id):
            # Pipelines poll ctx.cancelled and raise their own "cancelled" errors.
            _finish(ctx, JobStatus.cancelled, message="cancelled")
            return
        log.error("job %s (%s) attempt %s failed", job_id, ctx.stage, ctx.attempt, exc_info=error)
        _fail(ctx, stage, public_error(error), retry=True)
        return
    if not _finish(ctx, JobStatus.done):
        return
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
        if not _owned(job, ctx):
            return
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


def sweep_stale(stale_after: timedelta = STALE_AFTER) -> dict[str, list[int]]:
    """Jobs left `running` by a worker that died: found by a heartbeat older than `stale_after`, or at
    once when their owner record names a dead process of this host. Each is queued again while
    attempts remain (the lost attempt counts), cancelled if a cancel was asked for, and otherwise
    failed with a message. Returns the job ids by outcome."""
    cutoff = utcnow() - stale_after
    outcome: dict[str, list[int]] = {"requeued": [], "failed": [], "cancelled": []}
    failed: list[tuple[StageContext, str]] = []
    # A read first: nearly every sweep finds nothing, and need not take the write lock to learn that.
    with session_scope(write=False) as session:
        suspects = {job.id: job.attempts for job in session.exec(select(Job).where(Job.status == JobStatus.running))
                    if _why_dead(job, cutoff)}
    if not suspects:
        return outcome
    with session_scope() as session:
        # SQLite: the write transaction (BEGIN IMMEDIATE) makes concurrent sweepers take turns;
        # elsewhere the row locks do, and a row another sweeper holds is its to handle.
        running = session.exec(select(Job).where(Job.id.in_(suspects), Job.status == JobStatus.running)
                               .with_for_update(skip_locked=True)).all()
        for job in running:
            how = _why_dead(job, cutoff)  # again: it may have stamped since the read
            if how is None or job.attempts != suspects[job.id]:
                continue
            if job.cancel_requested:
                job.status, job.finished_at, job.message = JobStatus.cancelled, utcnow(), "cancelled"
                outcome["cancelled"].append(job.id)
            elif job.attempts < job.max_attempts:
                job.status = JobStatus.queued
                job.message = f"re-queued: its worker {how} during attempt {job.attempts}"
                outcome["requeued"].append(job.id)
            else:
                error = (f"its worker {how} during attempt {job.attempts} of {job.max_attempts} "
                         "(killed or crashed); retry to run it again")
                job.status, job.finished_at, job.error, job.message = JobStatus.failed, utcnow(), error, "failed"
                outcome["failed"].append(job.id)
                failed.append((StageContext(job.id, job.procedure_id, job.stage, dict(job.params), get_settings(),
                                            attempt=job.attempts), error))
            log.warning("job %s (%s): worker %s during attempt %s -> %s", job.id, job.stage, how, job.attempts,
                        job.status)
    for job_id in outcome["requeued"]:
        dispatch(job_id)
    for ctx, error in failed:
        on_failure = STAGES[ctx.stage].on_failure if ctx.stage in STAGES else None
        if on_failure:
            try:
                on_failure(ctx, error)
            except Exception:  # noqa: BLE001 - the job is already failed; the hook's error is only logged
                log.exception("on_failure of job %s (%s) failed", ctx.job_id, ctx.stage)
    return outcome


def _why_dead(job: Job, cutoff: datetime) -> str | None:
    beat = job.heartbeat_at or job.started_at
    if beat is None or as_utc(beat) < cutoff:
        return "stopped responding"
    if owner_is_dead(read_owner(job.id), job.attempts):
        return "process is gone"
    return None


def as_utc(at: datetime) -> datetime:
    """SQLite hands datetimes back without their UTC offset."""
    return at if at.tzinfo else at.replace(tzinfo=UTC)
