"""`lesionmap worker`: a huey consumer that runs pipeline jobs from the configured queue."""

from __future__ import annotations

import argparse
import logging

from app.config import get_settings

NAME = "worker"
HELP = "Run a background worker that takes jobs from the queue (SQLite file or Redis)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=int, default=1, help="concurrent jobs in this process (default 1)")


def run(args: argparse.Namespace) -> int:
    from huey.consumer import Consumer

    from app.migrate import upgrade
    from app.workers.runner import requeue_stale
    from app.workers.tasks import huey

    settings = get_settings()
    if settings.queue_backend == "immediate":
        raise ValueError("LESIONMAP_QUEUE_BACKEND=immediate runs jobs in-process; a worker needs sqlite or redis")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    upgrade()
    requeued = requeue_stale()
    if requeued:
        logging.getLogger("lesionmap.worker").info("re-queued %d stale jobs", requeued)
    print(f"lesionmap worker: queue {settings.queue_backend} "
          f"({settings.queue_path if settings.queue_backend == 'sqlite' else settings.redis_url})", flush=True)
    Consumer(huey, workers=max(1, args.workers), worker_type="thread", periodic=False).run()
    return 0
