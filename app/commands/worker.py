"""`lesionmap worker`: a huey consumer that runs pipeline jobs from the configured queue, with a
housekeeping thread that re-queues the jobs of workers that died."""

from __future__ import annotations

import argparse
import logging
import os
import signal

from app.core.config import get_settings
from app.core.urls import redact_url

NAME = "worker"
HELP = "Run a background worker that takes jobs from the queue (SQLite file or Redis)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=int, default=None,
                        help="concurrent jobs in this process (default LESIONMAP_WORKER_THREADS: one per CPU)")
    parser.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)  # set by `serve`


def _exit_with_parent(parent_pid: int) -> None:
    """SIGTERM when the parent dies (Linux prctl PR_SET_PDEATHSIG); elsewhere the monitor's parent
    check stops the worker within one sweep interval."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # it died before prctl took effect
        raise SystemExit(0)


def job_threads(asked: int) -> int:
    """`asked` jobs at once, or one per CPU this process may run on when 0."""
    if asked > 0:
        return asked
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def run(args: argparse.Namespace) -> int:
    from huey.consumer import Consumer

    from app.core.migrate import upgrade
    from app.workers.monitor import WorkerMonitor
    from app.workers.runner import huey

    settings = get_settings()
    if settings.queue_backend == "immediate":
        raise ValueError("LESIONMAP_QUEUE_BACKEND=immediate runs jobs in-process; a worker needs sqlite or redis")
    if args.parent_pid is not None:
        _exit_with_parent(args.parent_pid)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if settings.worker_nice:
        os.nice(settings.worker_nice)  # the job threads inherit it: every stage yields to the server
    upgrade()
    # The first sweep runs before the consumer takes work: jobs a dead worker left are queued again.
    monitor = WorkerMonitor(parent_pid=args.parent_pid).start()
    where = settings.queue_path if settings.queue_backend == "sqlite" else redact_url(settings.redis_url)
    threads = job_threads(args.workers if args.workers is not None else settings.worker_threads)
    print(f"lesionmap worker: queue {settings.queue_backend} ({where}), {threads} job thread(s), "
          f"nice +{settings.worker_nice}", flush=True)
    try:
        Consumer(huey, workers=threads, worker_type="thread", periodic=False).run()
    finally:
        monitor.stop()
    return 0
