"""Runs one Job row: the only code that moves a job between states.

A fanned-out stage (Layers 2 and 3: one part job per track) runs in three steps: its job lists the
parts, creates one job row per part and waits (status `waiting`, holding no worker); any worker takes
the parts; when the last part ends, the job is queued again and joins them (or fails, or is
cancelled, naming its parts). Cancelling the job cancels its parts; retrying it retries the parts
that did not finish. A part's progress moves its job's."""

from __future__ import annotations

import logging
import re
import threading
from datetime import datetime, timedelta
from typing import Any

from sqlmodel import Session, select, update

from app.core.config import get_settings
from app.core.db import session_scope
from app.core.fields import as_utc
from app.models import Job, JobStatus, utcnow
from app.stages import STAGES, Part, Stage, stage_of
from app.workers.context import ENDED, PARTS_SHARE, JobCancelled, JobContext, JobLost, update_parts_progress
from app.workers.faults import AFTER_DONE, AFTER_FOLLOWUPS_CREATED, BEFORE_OUTCOME, kill_point
from app.workers.heartbeat import HEARTBEAT_INTERVAL_S, JobHeartbeat, owner_is_dead, read_owner
from app.workers.queue import huey

log = logging.getLogger("lesionmap.worker")

# A running job whose heartbeat is older than this is taken for dead: six missed beats, so a busy
# database or a loaded machine does not re-queue live work, and a killed worker is found within a
# minute (cutoff plus one sweep). A setting would be better (LESIONMAP_JOB_STALE_AFTER_S).
STALE_AFTER = timedelta(seconds=6 * HEARTBEAT_INTERVAL_S)
# How often a worker sweeps for stale jobs (and stamps its own liveness).
SWEEP_INTERVAL_S = HEARTBEAT_INTERVAL_S
ERROR_MAX_CHARS = 300

# Held by the job thread running a whole-video stage (Stage.whole_video). Re-entrant: in immediate
# mode a stage's follow-ups run inside it, on the same thread.
_WHOLE_VIDEO = threading.RLock()
RETRY_LATER_S = 5
# The back-off after a worker death (job_death_backoff_s, doubling per death) stops growing here: a
# raised death allowance must not park a job for hours.
DEATH_BACKOFF_MAX_S = 900.0
# What the runner itself writes in Job.message (the stage's own reports say where it was).
_RUNNER_MESSAGES = ("re-queued", "retrying", "queued for retry")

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


def _new_job(session: Session, procedure_id: int, stage: str, params: dict[str, Any]) -> Job:
    job = Job(procedure_id=procedure_id, stage=stage, params=params, max_attempts=get_settings().job_max_attempts)
    session.add(job)
    session.flush()
    return job


def enqueue(session: Session, procedure_id: int, stage: str, params: dict[str, Any] | None = None) -> Job:
    """Create the Job row, commit it, then hand its id to the queue (part stages are the runner's)."""
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}")
    job = _new_job(session, procedure_id, stage, params or {})
    job_id = job.id
    # Commit and dispatch with no attribute access in between: a refresh would open a new write
    # transaction, and in immediate mode the job runs inside dispatch() and needs that lock.
    session.commit()
    dispatch(job_id)
    return job


@huey.task()
def run_job(job_id: int) -> None:
    """The queue's only task: it takes an id; the Job row carries everything else."""
    execute_job(job_id)


def dispatch(job_id: int) -> None:
    run_job(job_id)


def _has_parts(session: Session, job_id: int) -> bool:
    return session.exec(select(Job.id).where(Job.parent_id == job_id).limit(1)).first() is not None


def _start(job_id: int) -> JobContext | None:
    ctx, settle = None, None
    with session_scope() as session:
        job = session.get(Job, job_id)
        if job is None or job.status != JobStatus.queued:
            return None  # already handled: a duplicate delivery must not run a stage twice
        if job.cancel_requested:
            job.status, job.finished_at = JobStatus.cancelled, utcnow()
            settle = job.parent_id
        else:
            job.status, job.attempts = JobStatus.running, job.attempts + 1
            # A join continues the job that fanned out: its start is when the stage started.
            if job.started_at is None or not _has_parts(session, job.id):
                job.started_at = utcnow()
            job.heartbeat_at = utcnow()
            job.error, job.not_before = None, None
            log.info("job %s (%s) of procedure %s: attempt %s starts", job.id, job.stage, job.procedure_id,
                     job.attempts)
            ctx = JobContext(job.id, job.procedure_id, job.stage, dict(job.params), get_settings(),
                               attempt=job.attempts, parent_id=job.parent_id)
    if settle is not None:
        settle_parts(settle)
    return ctx


def _owned(job: Job | None, ctx: JobContext) -> bool:
    """Whether the row is still this attempt's: a sweeper may have re-queued it (this process looked
    dead), and then a late result must not overwrite the new attempt's state."""
    if job is not None and job.status == JobStatus.running and job.attempts == ctx.attempt:
        return True
    log.warning("job %s attempt %s no longer owns its row; its outcome is dropped", ctx.job_id, ctx.attempt)
    return False


def _finish(ctx: JobContext, status: JobStatus, message: str | None = None, followups: bool = False) -> bool:
    with session_scope() as session:
        job = session.get(Job, ctx.job_id)
        if not _owned(job, ctx):
            return False
        job.status, job.finished_at, job.error = status, utcnow(), None
        if status == JobStatus.done:
            job.progress, job.followups_pending = 1.0, followups
        if message:
            job.message = message[:500]
        return True


def _before_start(job_id: int) -> tuple[Stage | None, float]:
    """The queued job's stage (None for a part or a job not queued), and how many seconds it must wait
    before it starts: what is left of its back-off after a worker death (Job.not_before), or
    RETRY_LATER_S while a stage it reads (Stage.waits_for) is being built for the same procedure
    (queued, running or waiting for its parts)."""
    with session_scope(write=False) as session:
        job = session.get(Job, job_id)
        if job is None or job.status != JobStatus.queued:
            return None, 0.0
        if job.not_before is not None and (left := (as_utc(job.not_before) - utcnow()).total_seconds()) > 0:
            return STAGES.get(job.stage), left
        if job.stage not in STAGES:
            return None, 0.0
        stage = STAGES[job.stage]
        pending = bool(stage.waits_for) and session.exec(select(Job.id).where(
            Job.procedure_id == job.procedure_id, Job.stage.in_(stage.waits_for), Job.id != job.id,
            Job.status.in_([JobStatus.queued, JobStatus.running, JobStatus.waiting])).limit(1)).first() is not None
        return stage, RETRY_LATER_S if pending else 0.0


def execute_job(job_id: int) -> None:
    """Runs the job, except when it must not start yet: during its back-off after a worker death (a
    delivery that came early, a duplicate), while a stage it reads is being built for its procedure
    (identity while Layer 1 runs: its result would be replaced at once), or when it is a whole-video
    one and this process runs another. Such a job goes back to the queue for the rest of its back-off
    or RETRY_LATER_S, still `queued` (a cancel stops it before it starts), so this thread takes other
    work meanwhile, another worker may take it, and its delivery outlives this process. In immediate
    mode (one caller's thread, nothing to deliver it again) it runs at once, a whole-video one after
    the one running."""
    stage, wait_s = _before_start(job_id)
    immediate = _immediate()
    if wait_s > 0 and not immediate:
        dispatch_later(job_id, wait_s)
        return
    if stage is None or not stage.whole_video:
        _execute(job_id)
        return
    if not _WHOLE_VIDEO.acquire(blocking=immediate):
        dispatch_later(job_id, RETRY_LATER_S)
        return
    try:
        _execute(job_id)
    finally:
        _WHOLE_VIDEO.release()


def _immediate() -> bool:
    return huey.immediate


def dispatch_later(job_id: int, delay_s: float) -> None:
    run_job.schedule((job_id,), delay=delay_s)


def _execute(job_id: int) -> None:
    ctx = _start(job_id)
    if ctx is None:
        return
    stage = stage_of(ctx.stage)
    parts: list[dict[str, Any]] = []
    # The owner record lasts until the attempt's outcome is written and what it asks for is queued: a
    # worker killed between the stage's end and those writes is found dead at once, as one killed
    # mid-stage is, not only when its heartbeat is past the cutoff.
    with JobHeartbeat(ctx) as heartbeat:
        try:
            if stage.parts is None:
                stage.run(ctx)
            else:
                parts = _parts_or_join(ctx, stage)
            error = None
        except Exception as exc:  # noqa: BLE001 - any stage error is recorded on the job, never lost
            error = exc
        heartbeat.stop_beating()
        if ctx.lost:
            return  # the sweeper re-queued or failed the job: that attempt's state wins
        kill_point(BEFORE_OUTCOME, ctx.stage)
        if error is None and parts:
            _wait_for_parts(ctx, stage, parts)
            return
        _settle_attempt(ctx, stage, error)
    if ctx.parent_id is not None:
        settle_parts(ctx.parent_id)


def _settle_attempt(ctx: JobContext, stage: Stage, error: BaseException | None) -> None:
    if isinstance(error, JobLost):
        return
    if isinstance(error, JobCancelled):
        _finish(ctx, JobStatus.cancelled, message="cancelled")
        return
    if error is not None:
        if _cancel_requested(ctx.job_id):
            # Pipelines poll ctx.cancelled and raise their own "cancelled" errors.
            _finish(ctx, JobStatus.cancelled, message="cancelled")
            return
        log.error("job %s (%s) attempt %s failed", ctx.job_id, ctx.stage, ctx.attempt, exc_info=error)
        _fail(ctx, stage, public_error(error), retry=True)
        return
    if not _finish(ctx, JobStatus.done, followups=stage.then is not None):
        return
    kill_point(AFTER_DONE, ctx.stage)
    if stage.then:
        _queue_followups(ctx, stage)


def _queue_followups(ctx: JobContext, stage: Stage) -> list[int]:
    """The stages a done job asks for (Stage.then), each created unless one alike is queued, handed to
    the queue, and then the job's outbox (Job.followups_pending) closed. Returns their job ids.

    A worker killed on the way leaves the outbox open and the sweep calls this again: `then` only reads
    (or removes what is already gone), a follow-up the dead worker created is found alike and handed to
    the queue again (a duplicate delivery runs nothing twice), and one it had already handed over and
    that has started is asked for again, which re-runs a stage, never loses one."""
    asked = stage.then(ctx) if stage.then else []
    with session_scope() as session:
        # The row lock (PostgreSQL; SQLite's write transaction) makes two sweepers take turns.
        job = session.exec(select(Job).where(Job.id == ctx.job_id).with_for_update()).first()
        if job is None or not job.followups_pending:
            return []  # another sweeper closed it
        ids = [_queued_alike(session, ctx.procedure_id, name, params) or
               _new_job(session, ctx.procedure_id, name, params).id for name, params in asked]
    kill_point(AFTER_FOLLOWUPS_CREATED, ctx.stage)
    for job_id in ids:
        dispatch(job_id)
    with session_scope() as session:
        session.exec(update(Job).where(Job.id == ctx.job_id).values(followups_pending=False))
    return ids


def _queued_alike(session: Session, procedure_id: int, stage: str, params: dict[str, Any]) -> int | None:
    """The procedure's job of `stage` with these params that has not started, if any: it will read
    what this job saved (saved before this job was marked done), so a second one would redo its work.
    Identity is asked for by tracking and by Layer 1; on a worker running both at once, once is enough."""
    queued = session.exec(select(Job).where(Job.procedure_id == procedure_id, Job.stage == stage,
                                            Job.status == JobStatus.queued, Job.started_at.is_(None))
                          .order_by(Job.id)).all()
    return next((job.id for job in queued if job.params == params and not job.cancel_requested), None)


def _parts_or_join(ctx: JobContext, stage: Stage) -> list[dict[str, Any]]:
    """A fanned-out stage's run: the first time, the params of its parts (none: nothing to do, the
    stage said why); once its parts are done, the join. Returns the parts still to create."""
    with session_scope(write=False) as session:
        done = list(session.exec(select(Job).where(Job.parent_id == ctx.job_id).order_by(Job.id)).all())
    if not done:
        return stage.parts(ctx)
    unfinished = [p.id for p in done if p.status != JobStatus.done]
    if unfinished:  # a job is queued to join only once every part is done; a race must not join early
        raise RuntimeError(f"part jobs {unfinished[:5]} are not done; retry them first")
    ctx.progress(PARTS_SHARE, f"joining {len(done)} part jobs")
    stage.join(ctx, [Part(p.id, dict(p.params), p.engine_name, p.engine_version) for p in done])
    return []


def _wait_for_parts(ctx: JobContext, stage: Stage, parts: list[dict[str, Any]]) -> None:
    """Create the part jobs and hand them to the queue; the job waits for them, holding no worker."""
    with session_scope() as session:
        job = session.get(Job, ctx.job_id)
        if not _owned(job, ctx):
            return
        rows = [Job(procedure_id=ctx.procedure_id, parent_id=ctx.job_id, stage=stage.part, params=params,
                    max_attempts=job.max_attempts) for params in parts]
        session.add_all(rows)
        session.flush()
        ids = [row.id for row in rows]
        job.status, job.progress, job.message = JobStatus.waiting, 0.0, f"0 of {len(ids)} part jobs done"
        job.heartbeat_at = None
    log.info("job %s (%s) waits for %s part jobs", ctx.job_id, ctx.stage, len(ids))
    for part_id in ids:
        dispatch(part_id)


def settle_parts(parent_id: int) -> None:
    """After a part job changed: its waiting job's progress, and once every part has ended, the job's
    next step: queued again to join (all done), failed (naming the first failure) or cancelled."""
    then, failure = None, None
    with session_scope() as session:
        parent = session.get(Job, parent_id)
        parts = update_parts_progress(session, parent_id)
        if parent is None or parent.status != JobStatus.waiting or any(s not in ENDED for s, _, _ in parts):
            return
        done = sum(s == JobStatus.done for s, _, _ in parts)
        failed = [error for s, _, error in parts if s == JobStatus.failed]
        if done == len(parts):
            parent.status, parent.message = JobStatus.queued, f"joining its {len(parts)} part jobs"
            # The join is a run of its own, with the attempts and worker deaths a job gets.
            parent.max_attempts = parent.attempts + get_settings().job_max_attempts
            parent.deaths = 0
            then = "join"
        elif failed and not parent.cancel_requested:
            parent.status, parent.finished_at, parent.message = JobStatus.failed, utcnow(), "failed"
            parent.error = (f"{len(failed)} of {len(parts)} part jobs failed; the first: {failed[0]}"
                            )[:ERROR_MAX_CHARS]
            failure = (JobContext(parent.id, parent.procedure_id, parent.stage, dict(parent.params),
                                    get_settings(), attempt=parent.attempts), parent.error)
        else:
            parent.status, parent.finished_at, parent.message = JobStatus.cancelled, utcnow(), "cancelled"
        log.info("job %s (%s): its %s part jobs ended -> %s", parent.id, parent.stage, len(parts), parent.status)
    if then:
        dispatch(parent_id)
    elif failure:
        on_failure = STAGES[failure[0].stage].on_failure if failure[0].stage in STAGES else None
        if on_failure:
            on_failure(*failure)


def _cancel_requested(job_id: int) -> bool:
    with session_scope(write=False) as session:
        return bool(session.get(Job, job_id).cancel_requested)


def _fail(ctx: JobContext, stage: Any, error: str, retry: bool) -> None:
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
    """Queued jobs are cancelled at once; running ones stop at their next progress report. A waiting
    job's parts are cancelled so, and the job is cancelled when the last of them has stopped."""
    job.cancel_requested = True
    if job.status == JobStatus.queued:
        job.status, job.finished_at, job.message = JobStatus.cancelled, utcnow(), "cancelled"
    settle = job.id if job.status == JobStatus.waiting else job.parent_id
    if job.status == JobStatus.waiting:
        for part in session.exec(select(Job).where(Job.parent_id == job.id, Job.status.in_(
                [JobStatus.queued, JobStatus.running]))).all():
            part.cancel_requested = True
            if part.status == JobStatus.queued:
                part.status, part.finished_at, part.message = JobStatus.cancelled, utcnow(), "cancelled"
            session.add(part)
    session.add(job)
    session.commit()
    if settle is not None:
        settle_parts(settle)
    session.refresh(job)
    return job


def _requeue(job: Job, message: str) -> None:
    job.status, job.cancel_requested, job.error = JobStatus.queued, False, None
    job.progress, job.message, job.finished_at = 0.0, message, None
    job.max_attempts = max(job.max_attempts, job.attempts + 1)
    # A person's retry starts the death allowance afresh (after a fix, or with more memory).
    job.deaths, job.not_before = 0, None


def retry(session: Session, job: Job) -> Job:
    """A new attempt of a failed or cancelled job (same row, attempts keep counting). A fanned-out
    job whose parts did not all finish retries those parts and waits again; a part's retry reopens its
    job."""
    if job.status not in (JobStatus.failed, JobStatus.cancelled):
        raise ValueError(f"only failed or cancelled jobs can be retried (this one is {job.status})")
    parts = list(session.exec(select(Job).where(Job.parent_id == job.id)).all())
    again = [p for p in parts if p.status in (JobStatus.failed, JobStatus.cancelled)]
    if again:
        for part in again:
            _requeue(part, "queued for retry")
            session.add(part)
        job.status, job.cancel_requested, job.error, job.finished_at = JobStatus.waiting, False, None, None
        job.message = f"retrying {len(again)} of {len(parts)} part jobs"
        queued = [p.id for p in again]
    else:
        _requeue(job, "queued for retry")
        queued = [job.id]
        parent = session.get(Job, job.parent_id) if job.parent_id is not None else None
        if parent is not None and parent.status in (JobStatus.failed, JobStatus.cancelled):
            parent.status, parent.cancel_requested, parent.error, parent.finished_at = (
                JobStatus.waiting, False, None, None)
            parent.message = "waiting for a retried part job"
            session.add(parent)
    session.add(job)
    session.commit()
    for job_id in queued:
        dispatch(job_id)
    session.refresh(job)
    return job


def sweep_stale(stale_after: timedelta = STALE_AFTER) -> dict[str, list[int]]:
    """Jobs left `running` by a worker that died: found by a heartbeat older than `stale_after`, or at
    once when their owner record names a dead process of this host. A death is not the job's error: it
    does not use up an attempt (max_attempts), it counts against job_max_deaths. Each such job is
    cancelled if a cancel was asked for, queued again after a back-off that doubles per death while
    deaths remain, and otherwise failed with a message that says its worker kept dying. Then the done
    jobs whose worker died before it queued their follow-ups get them. Returns the job ids by outcome."""
    cutoff = utcnow() - stale_after
    outcome: dict[str, list[int]] = {"requeued": [], "failed": [], "cancelled": [], "followed_up": []}
    failed: list[tuple[JobContext, str]] = []
    delays: dict[int, float] = {}
    # A read first: nearly every sweep finds nothing, and need not take the write lock to learn that.
    with session_scope(write=False) as session:
        suspects = {job.id: job.attempts for job in session.exec(select(Job).where(Job.status == JobStatus.running))
                    if _why_dead(job, cutoff)}
    parents_to_settle = _unsettled_waiting_jobs()
    if suspects:
        settings = get_settings()
        with session_scope() as session:
            # SQLite: the write transaction (BEGIN IMMEDIATE) makes concurrent sweepers take turns;
            # elsewhere the row locks do, and a row another sweeper holds is its to handle.
            running = session.exec(select(Job).where(Job.id.in_(suspects), Job.status == JobStatus.running)
                                   .with_for_update(skip_locked=True)).all()
            for job in running:
                how = _why_dead(job, cutoff)  # again: it may have stamped since the read
                if how is None or job.attempts != suspects[job.id]:
                    continue
                job.deaths += 1
                if job.cancel_requested:
                    job.status, job.finished_at, job.message = JobStatus.cancelled, utcnow(), "cancelled"
                    outcome["cancelled"].append(job.id)
                elif job.deaths < settings.job_max_deaths:
                    delays[job.id] = death_backoff_s(job.deaths, settings.job_death_backoff_s)
                    job.status, job.not_before = JobStatus.queued, utcnow() + timedelta(seconds=delays[job.id])
                    job.max_attempts += 1  # the attempt the death cost is given back
                    job.message = (f"re-queued: its worker {how} during attempt {job.attempts} (death {job.deaths} "
                                   f"of at most {settings.job_max_deaths}); it runs again in {delays[job.id]:.0f} s")
                    outcome["requeued"].append(job.id)
                else:
                    error = death_error(job)
                    job.status, job.finished_at, job.error, job.message = JobStatus.failed, utcnow(), error, "failed"
                    outcome["failed"].append(job.id)
                    failed.append((JobContext(job.id, job.procedure_id, job.stage, dict(job.params), settings,
                                                attempt=job.attempts), error))
                if job.status != JobStatus.queued and job.parent_id is not None:
                    parents_to_settle.add(job.parent_id)
                log.warning("job %s (%s): worker %s during attempt %s (death %s) -> %s", job.id, job.stage, how,
                            job.attempts, job.deaths, job.status)
    for job_id in outcome["requeued"]:
        if delays[job_id] > 0:
            dispatch_later(job_id, delays[job_id])
        else:
            dispatch(job_id)
    for ctx, error in failed:
        on_failure = STAGES[ctx.stage].on_failure if ctx.stage in STAGES else None
        if on_failure:
            try:
                on_failure(ctx, error)
            except Exception:  # noqa: BLE001 - the job is already failed; the hook's error is only logged
                log.exception("on_failure of job %s (%s) failed", ctx.job_id, ctx.stage)
    for parent_id in sorted(parents_to_settle):
        settle_parts(parent_id)
    outcome["followed_up"] = _complete_followups(cutoff)
    return outcome


def death_backoff_s(deaths: int, base_s: float) -> float:
    """How long a job waits after its worker's `deaths`-th death: base, 2 x base, 4 x base, ..."""
    return min(base_s * 2 ** (deaths - 1), DEATH_BACKOFF_MAX_S)


def death_error(job: Job) -> str:
    """Why a job whose worker kept dying failed, and where it was last seen: a stage killed at the
    same place each time (by the kernel's OOM killer, on a huge video) shows it here."""
    beat = job.heartbeat_at or job.started_at
    seen = f"{as_utc(beat):%Y-%m-%d %H:%M:%S} UTC" if beat else "never"
    said = job.message if job.message and not job.message.startswith(_RUNNER_MESSAGES) else ""
    return (f"the worker process died {job.deaths} times while running this job; last seen {seen} at "
            f"{100 * job.progress:.0f} %{f' ({said[:60]})' if said else ''} — possibly out of memory; "
            "retry to run it again")[:ERROR_MAX_CHARS]


def _complete_followups(cutoff: datetime) -> list[int]:
    """Done jobs whose worker died after it marked them done and before it handed their follow-ups to
    the queue (the outbox is still open): its owner record names a dead process of this host, or the
    job ended before the cutoff. Their follow-ups are queued now."""
    with session_scope(write=False) as session:
        left = [JobContext(job.id, job.procedure_id, job.stage, dict(job.params), get_settings(),
                           attempt=job.attempts, parent_id=job.parent_id)
                for job in session.exec(select(Job).where(Job.followups_pending, Job.status == JobStatus.done))
                if as_utc(job.finished_at) < cutoff or owner_is_dead(read_owner(job.id), job.attempts)]
    completed = []
    for ctx in left:
        log.warning("job %s (%s): its worker died before it queued the stages that follow; queuing them",
                    ctx.job_id, ctx.stage)
        try:
            _queue_followups(ctx, STAGES.get(ctx.stage) or Stage(ctx.stage))
            completed.append(ctx.job_id)
        except Exception:  # noqa: BLE001 - the outbox stays open and the next sweep tries again
            log.exception("could not queue the follow-ups of job %s (%s)", ctx.job_id, ctx.stage)
    return completed


def _unsettled_waiting_jobs() -> set[int]:
    """Waiting jobs none of whose parts is queued or running: the worker that ended the last part died
    before it moved the job on."""
    with session_scope(write=False) as session:
        waiting = session.exec(select(Job.id).where(Job.status == JobStatus.waiting)).all()
        if not waiting:
            return set()
        busy = set(session.exec(select(Job.parent_id).where(
            Job.parent_id.in_(waiting), Job.status.in_([JobStatus.queued, JobStatus.running]))).all())
    return set(waiting) - busy


def _why_dead(job: Job, cutoff: datetime) -> str | None:
    beat = job.heartbeat_at or job.started_at
    if beat is None or as_utc(beat) < cutoff:
        return "stopped responding"
    if owner_is_dead(read_owner(job.id), job.attempts):
        return "process is gone"
    return None


