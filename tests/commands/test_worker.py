"""`lesionmap worker` names its queue without the Redis password, runs a job per CPU at a lower CPU
priority, and a refused setting does not echo the password."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _env(tmp_path, redis_url: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LESIONMAP_")}
    env.update(LESIONMAP_DATA_DIR=str(tmp_path / "data"), LESIONMAP_QUEUE_BACKEND="redis",
               LESIONMAP_REDIS_URL=redis_url, PYTHONPATH=REPO)
    return env


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_worker_prints_the_redis_url_without_its_password(tmp_path):
    # Nothing listens there: the worker starts, prints its queue, and keeps failing to reach it.
    url = f"redis://worker:hunter2@127.0.0.1:{_closed_port()}/3"
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "worker"], env=_env(tmp_path, url), cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = []
    try:
        for line in proc.stdout:
            seen.append(line)
            if line.startswith("lesionmap worker:") or len(seen) > 5000:
                break
        niceness = os.getpriority(os.PRIO_PROCESS, proc.pid)
        time.sleep(3)  # and what the consumer logs while it fails to reach the queue
    finally:
        proc.kill()
        rest, _ = proc.communicate(timeout=30)
    text = "".join(seen) + rest
    assert "hunter2" not in text
    assert f"lesionmap worker: queue redis (redis://worker:***@127.0.0.1:{url.rsplit(':', 1)[1]})" in text, text[-2000:]
    # LESIONMAP_WORKER_THREADS' default: one job at a time per CPU the worker may use
    assert f"{len(os.sched_getaffinity(0))} job thread(s)" in text, text[-2000:]
    # LESIONMAP_WORKER_NICE's default: the pipeline yields the cores to the server it shares them with
    assert niceness == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10)


def test_a_refused_redis_url_is_not_echoed_in_the_error(tmp_path):
    result = subprocess.run([sys.executable, "-m", "app.cli", "worker"], env=_env(tmp_path, "http://:hunter2@queue/0"),
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "LESIONMAP_REDIS_URL must be a redis:// URL" in result.stderr + result.stdout
    assert "hunter2" not in result.stderr + result.stdout
