"""`lesionmap serve`: migrate, start one worker process, and serve the web app on loopback."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys

from app.config import get_settings

NAME = "serve"
HELP = "Serve the review tool (binds 127.0.0.1 by default) with one background worker"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--no-worker", action="store_true", help="do not start a worker (run `lesionmap worker`)")


def _die_with_parent() -> None:
    """The worker gets SIGTERM when this process dies, however it dies (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except OSError:
        pass  # not Linux: the finally block below still stops the worker on a normal exit


def serve(host: str, port: int, start_worker: bool) -> int:
    import uvicorn

    from app.migrate import upgrade

    settings = get_settings()
    upgrade()
    worker = None
    if start_worker and settings.queue_backend != "immediate":
        worker = subprocess.Popen([sys.executable, "-m", "app.cli", "worker"], preexec_fn=_die_with_parent)
    print(f"lesionmap {'(with worker) ' if worker else ''}serving at http://{host}:{port}/", flush=True)
    try:
        uvicorn.run("app.main:create_app", factory=True, host=host, port=port, log_level="info")
    finally:
        if worker:
            worker.terminate()
            try:
                worker.wait(timeout=10)
            except subprocess.TimeoutExpired:
                worker.kill()
    return 0


def run(args: argparse.Namespace) -> int:
    return serve(args.host, args.port, not args.no_worker)
