"""`lesionmap serve`: migrate, remove orphaned files (`lesionmap sweep`), start one worker process
(restarted when it dies), and serve the web app on loopback."""

from __future__ import annotations

import argparse
import os
import sys

from app.core.config import Settings, get_settings

NAME = "serve"
HELP = "Serve the review tool (binds 127.0.0.1 by default) with one background worker"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--no-worker", action="store_true", help="do not start a worker (run `lesionmap worker`)")


def worker_argv() -> list[str]:
    # The worker stops when this process dies, however it dies (it watches this pid).
    return [sys.executable, "-m", "app.cli", "worker", "--parent-pid", str(os.getpid())]


def uvicorn_config(settings: Settings, host: str, port: int, app: object = "app.main:create_app"):  # noqa: ANN201
    """uvicorn's settings for the app. uvicorn by default believes X-Forwarded-For from loopback (and
    FORWARDED_ALLOW_IPS), which would let any local client choose the address the login throttle
    counts; here only LESIONMAP_TRUSTED_PROXIES may set it, and with none the headers are not read."""
    import uvicorn

    trusted = ",".join(part.strip() for part in settings.trusted_proxies.split(",") if part.strip())
    return uvicorn.Config(app, factory=isinstance(app, str), host=host, port=port, log_level="info",
                          proxy_headers=bool(trusted), forwarded_allow_ips=trusted)


def serve(host: str, port: int, start_worker: bool) -> int:
    import uvicorn

    from app.commands.sweep import sweep
    from app.core.migrate import upgrade
    from app.services.patients import describe_secret
    from app.workers.supervisor import Supervisor

    settings = get_settings()
    upgrade()
    swept = sweep(dry_run=False)
    if len(swept) > 1:  # the last line is the total; alone, nothing was found
        print("\n".join(f"sweep: {line}" for line in swept), flush=True)
    worker = None
    if start_worker and settings.queue_backend != "immediate":
        worker = Supervisor(worker_argv()).start()
    print(f"lesionmap {'(with worker) ' if worker else ''}serving at http://{host}:{port}/", flush=True)
    print(describe_secret(settings), flush=True)
    try:
        uvicorn.Server(uvicorn_config(settings, host, port)).run()
    finally:
        if worker:
            worker.stop()
    return 0


def run(args: argparse.Namespace) -> int:
    return serve(args.host, args.port, not args.no_worker)
