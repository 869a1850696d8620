"""Liveness of running jobs and of worker processes, independent of what a stage reports.

A stage may run for minutes without calling `ctx.progress` (a model load, one long OpenCV call), so
the job row's `heartbeat_at` is stamped by a daemon thread for as long as the attempt runs. A worker
killed with SIGKILL stops stamping at once; the sweep in `runner.sweep_stale` then finds the job.

Each attempt also leaves an owner record (host, pid, attempt) in the queue's key-value store, from its
start until its outcome is written and its follow-ups are queued, so that a sweeper on the same host
can tell a dead process at once instead of waiting out the stale cutoff.
The queue store is used because it is shared by exactly the processes that share the queue (a
SQLite file on one host, or one Redis), and it needs no schema of its own."""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from typing import Any

from sqlmodel import update

from app.core.db import session_scope
from app.models import Job, JobStatus, utcnow

log = logging.getLogger("lesionmap.worker")

# Every this many seconds a running attempt stamps its row; the stale cutoff is a multiple of it.
HEARTBEAT_INTERVAL_S = 5.0
WORKER_KEY = "lesionmap:worker-heartbeat"
_OWNER_PREFIX = "lesionmap:job-owner:"


def _huey():
    from app.workers.queue import huey

    return huey


def host_id() -> str:
    """Where a pid means something: the host name plus the pid namespace, since two containers can
    share a host name (host networking) while each sees only its own processes."""
    try:
        namespace = os.readlink("/proc/self/ns/pid")
    except OSError:
        namespace = ""
    return f"{socket.gethostname()} {namespace}".strip()


def owner_key(job_id: int) -> str:
    return f"{_OWNER_PREFIX}{job_id}"


def read_owner(job_id: int) -> dict[str, Any] | None:
    try:
        owner = _huey().get(owner_key(job_id), peek=True)
    except Exception:  # noqa: BLE001 - an unreadable record only means "fall back to heartbeat age"
        log.warning("could not read the owner record of job %s", job_id, exc_info=True)
        return None
    return owner if isinstance(owner, dict) else None


def pid_alive(pid: int) -> bool:
    """Whether a process of this host with this pid exists and is not a zombie (a killed child that
    its parent has not reaped yet still answers kill(pid, 0))."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            # The state follows the parenthesised command name, which may itself hold spaces.
            return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def owner_is_dead(owner: dict[str, Any] | None, attempt: int) -> bool:
    """True only when the record names this attempt, on this host, in a process that is gone. Any
    doubt (no record, another host, an older attempt) answers False: the heartbeat age decides."""
    if not owner or owner.get("attempt") != attempt or owner.get("host") != host_id():
        return False
    pid = owner.get("pid")
    return isinstance(pid, int) and pid != os.getpid() and not pid_alive(pid)


class JobHeartbeat:
    """Stamps one attempt's `heartbeat_at` from a daemon thread while the stage runs.

    The stamp is conditional on the row still being this attempt's (`running`, same `attempts`): when
    a sweeper has taken the job (this process was frozen past the cutoff, say), the stamp matches no
    row, and `ctx.lost` tells the stage to stop without writing its result over the new attempt's."""

    def __init__(self, ctx: Any, interval: float | None = None) -> None:
        self.ctx = ctx
        self.interval = HEARTBEAT_INTERVAL_S if interval is None else interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"heartbeat-job-{ctx.job_id}", daemon=True)

    def __enter__(self) -> JobHeartbeat:
        try:
            _huey().put(owner_key(self.ctx.job_id),
                        {"host": host_id(), "pid": os.getpid(), "attempt": self.ctx.attempt})
        except Exception:  # noqa: BLE001 - without the record a dead worker is still found by heartbeat age
            log.warning("could not record the owner of job %s", self.ctx.job_id, exc_info=True)
        self._thread.start()
        return self

    def stop_beating(self) -> None:
        """Before the attempt writes its outcome: a stamp after it would find the row no longer
        running and take the attempt for lost. The owner record stays until the context exits, so a
        worker killed while it writes the outcome is still found dead at once."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=self.interval + 35)

    def __exit__(self, *exc: object) -> None:
        self.stop_beating()
        try:
            _huey().delete(owner_key(self.ctx.job_id))
        except Exception:  # noqa: BLE001 - a stale record names a finished attempt and is ignored
            log.warning("could not remove the owner record of job %s", self.ctx.job_id, exc_info=True)

    def beat(self) -> bool:
        """One stamp; False when the row is no longer this attempt's."""
        with session_scope() as session:
            result = session.exec(update(Job).where(
                Job.id == self.ctx.job_id, Job.status == JobStatus.running, Job.attempts == self.ctx.attempt,
            ).values(heartbeat_at=utcnow()))
            owned = result.rowcount == 1
        if not owned:
            self.ctx.lost = True
            log.warning("job %s attempt %s was taken over by a sweeper; its stage stops", self.ctx.job_id,
                        self.ctx.attempt)
        return owned

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                if not self.beat():
                    return
            except Exception:  # noqa: BLE001 - a busy database must not kill the heartbeat; try again
                log.warning("heartbeat of job %s failed", self.ctx.job_id, exc_info=True)


def stamp_worker() -> None:
    """This worker process is alive (newest stamp of any worker wins: /health reports its age)."""
    _huey().put(WORKER_KEY, time.time())


def worker_heartbeat_age_s() -> float | None:
    at = _huey().get(WORKER_KEY, peek=True)
    return None if at is None else max(0.0, time.time() - float(at))
