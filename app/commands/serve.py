"""`lesionmap serve`: migrate, start one worker process (restarted when it dies), and serve the web
app on loopback."""

from __future__ import annotations

import argparse
import os
import sys

from app.core.config import get_settings

NAME = "serve"
HELP = "Serve the review tool (binds 127.0.0.1 by default) with one background worker"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--no-worker", action="store_true", help="do not start a worker (run `lesionmap worker`)")


def worker_argv() -> list[str]:
    # The worker stops when this process dies, however it dies (it watches this pid).
    return [sys.executable, "-m", "app.cli", "worker", "--parent-pid", str(os.getpid())]


def serve(host: str, port: int, start_worker: bool) -> int:
    import uvicorn

    from app.core.migrate import upgrade
    from app.workers.supervisor import Supervisor

    settings = get_settings()
    upgrade()
    worker = None
    if start_worker and settings.queue_backend != "immediate":
        worker = Supervisor(worker_argv()).start()
    print(f"lesionmap {'(with worker) ' if worker else ''}serving at http://{host}:{port}/", flush=True)
    try:
        uvicorn.run("app.main:create_app", factory=True, host=host, port=port, log_level="info")
    finally:
        if worker:
            worker.stop()
    return 0


def run(args: argparse.Namespace) -> int:
    return serve(args.host, args.port, not args.no_worker)
