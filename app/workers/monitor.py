"""The worker's housekeeping thread (its own liveness stamp and the stale-job sweep), and the
queue and worker state that /health reports."""

from __future__ import annotations

import logging
import os
import signal
import threading
from typing import Any

from sqlmodel import Session, func, select

from app.core.fields import as_utc
from app.models import Job, JobStatus, utcnow
from app.workers import heartbeat, runner

log = logging.getLogger("lesionmap.worker")


class WorkerMonitor:
    """Runs in each `lesionmap worker` process: every SWEEP_INTERVAL_S it stamps the worker's liveness
    and re-queues (or fails) jobs whose worker died. Any worker sweeps for all: a job killed with its
    worker is picked up by whichever worker is alive, or by the one `serve` restarts.

    With `parent_pid` (a worker started by `serve`), the worker stops when that parent is gone; Linux
    signals it at once (PR_SET_PDEATHSIG, set in `lesionmap worker`), this check covers the rest."""

    def __init__(self, interval: float = runner.SWEEP_INTERVAL_S, parent_pid: int | None = None) -> None:
        self.interval = interval
        self.parent_pid = parent_pid
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="lesionmap-monitor", daemon=True)

    def start(self) -> WorkerMonitor:
        self.tick()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.interval + 35)

    def tick(self) -> dict[str, list[int]]:
        if self.parent_pid is not None and os.getppid() != self.parent_pid:
            log.warning("the serve process %s is gone; this worker stops", self.parent_pid)
            os.kill(os.getpid(), signal.SIGTERM)
            return {}
        try:
            heartbeat.stamp_worker()
        except Exception:  # noqa: BLE001 - /health then reports the worker as silent, which is the truth
            log.warning("could not stamp the worker heartbeat", exc_info=True)
        outcome = runner.sweep_stale()
        if any(outcome.values()):
            log.warning("stale jobs: %s", {k: v for k, v in outcome.items() if v})
        return outcome

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.tick()
            except Exception:  # noqa: BLE001 - a busy database this round; the next tick tries again
                log.warning("worker housekeeping failed", exc_info=True)


def queue_health(session: Session, backend: str) -> dict[str, Any]:
    """Counts and ages only: /health is public, so it names no procedure, job or patient."""
    from app.workers.queue import huey

    counts = dict(session.exec(select(Job.status, func.count()).where(
        Job.status.in_([JobStatus.queued, JobStatus.running, JobStatus.waiting])).group_by(Job.status)).all())
    cutoff = utcnow() - runner.STALE_AFTER
    stale = session.exec(select(func.count()).select_from(Job).where(
        Job.status == JobStatus.running, (Job.heartbeat_at < cutoff) | (Job.heartbeat_at.is_(None)))).one()
    newest_beat = session.exec(select(func.max(Job.heartbeat_at)).where(Job.status == JobStatus.running)).one()
    queued, running = int(counts.get(JobStatus.queued, 0)), int(counts.get(JobStatus.running, 0))
    waiting = int(counts.get(JobStatus.waiting, 0))
    problems = []
    try:
        pending: int | None = int(huey.pending_count())
    except Exception:  # noqa: BLE001 - an unreachable queue is a state to report, not a 500
        log.warning("queue unreachable for /health", exc_info=True)
        pending = None
        problems.append("the queue is unreachable")
    in_process = backend == "immediate"
    worker_age = None
    if not in_process and pending is not None:
        try:
            worker_age = heartbeat.worker_heartbeat_age_s()
        except Exception:  # noqa: BLE001
            log.warning("worker heartbeat unreadable for /health", exc_info=True)
    alive = True if in_process else worker_age is not None and worker_age < runner.STALE_AFTER.total_seconds()
    if stale:
        problems.append(f"{stale} running job(s) without a heartbeat for {runner.STALE_AFTER.total_seconds():.0f} s")
    # A waiting job needs a worker too: to run its parts, and to join them once they are done.
    if not alive and (queued or running or waiting or pending):
        problems.append("jobs are waiting but no worker is alive")
    return {
        "queue": {"backend": backend, "pending": pending},
        "jobs": {"queued": queued, "running": running, "waiting": waiting, "stale": int(stale),
                 "newest_heartbeat_age_s": None if newest_beat is None else
                 round((utcnow() - as_utc(newest_beat)).total_seconds(), 1)},
        "worker": {"in_process": in_process, "alive": alive,
                   "heartbeat_age_s": None if worker_age is None else round(worker_age, 1)},
        "problems": problems,
    }
