"""The embedded topology for real: `serve --no-worker` and `lesionmap worker` as separate processes
on loopback, sharing the SQLite database and the SQLite huey queue."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import httpx
import pytest

from tests.utils.videos import write_video


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(args, env, **kw):
    return subprocess.Popen([sys.executable, "-m", "app.cli", *args], env=env, **kw)


def _wait_for(predicate, timeout=60.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            value = predicate()
            if value:
                return value
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def env(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("LESIONMAP_")}
    env.update(LESIONMAP_DATA_DIR=str(tmp_path / "data"), LESIONMAP_QUEUE_BACKEND="sqlite")
    return env


REDIS_URL = os.environ.get("LESIONMAP_TEST_REDIS_URL")


@pytest.mark.parametrize("backend", [
    "sqlite",
    pytest.param("redis", marks=pytest.mark.skipif(
        not REDIS_URL, reason="no loopback Redis (scripts/test.sh starts one when redis-server is installed)")),
])
def test_separate_worker_takes_jobs_from_the_queue(env, tmp_path, backend):
    env["LESIONMAP_QUEUE_BACKEND"] = backend
    if backend == "redis":
        env["LESIONMAP_REDIS_URL"] = REDIS_URL
    created = subprocess.run([sys.executable, "-m", "app.cli", "createuser", "doc@example.org",
                              "--password-stdin", "--name", "Dr W"], input="s3cret-pass\n", text=True,
                             env=env, capture_output=True, timeout=120)
    assert created.returncode == 0, created.stderr
    port = _free_port()
    server = _cli(["serve", "--no-worker", "--port", str(port)], env, stdout=subprocess.PIPE,
                  stderr=subprocess.STDOUT, text=True)
    worker = None
    try:
        base = f"http://127.0.0.1:{port}"
        _wait_for(lambda: httpx.get(f"{base}/health").status_code == 200, what="the server")
        client = httpx.Client(base_url=base)
        token = client.post("/api/login", json={"email": "doc@example.org", "password": "s3cret-pass"}
                            ).json()["csrf_token"]
        video = write_video(tmp_path / "w.mp4", frames=9)
        upload = client.post("/api/procedures", params={"filename": "w.mp4"}, content=video.read_bytes(),
                             headers={"X-CSRF-Token": token})
        assert upload.status_code == 201, upload.text
        job_id = upload.json()["job"]["id"]
        time.sleep(1.0)
        assert client.get(f"/api/jobs/{job_id}").json()["status"] == "queued"  # nobody consumes yet
        worker = _cli(["worker"], env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        job = _wait_for(lambda: (j := client.get(f"/api/jobs/{job_id}").json())["status"] == "done" and j,
                        what="the worker to finish the ingest job")
        assert job["attempts"] == 1
        procedure = client.get(f"/api/procedures/{upload.json()['procedure']['id']}").json()
        assert procedure["status"] == "ready" and procedure["frame_count"] == 9
    finally:
        for proc in (worker, server):
            if proc:
                proc.terminate()
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()


def test_createuser_rejects_short_password(env):
    result = subprocess.run([sys.executable, "-m", "app.cli", "createuser", "x@example.org", "--password-stdin"],
                            input="short\n", text=True, env=env, capture_output=True, timeout=120)
    assert result.returncode == 2 and "at least 8 characters" in result.stderr


def test_worker_refuses_immediate_queue(env):
    env = {**env, "LESIONMAP_QUEUE_BACKEND": "immediate"}
    result = subprocess.run([sys.executable, "-m", "app.cli", "worker"], env=env, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2 and "needs sqlite or redis" in result.stderr


def test_bad_settings_stop_the_cli_with_a_clear_message(env):
    env = {**env, "LESIONMAP_TRACKER_ENGINE": "sam2"}
    result = subprocess.run([sys.executable, "-m", "app.cli", "migrate"], env=env, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2 and "LESIONMAP_SAM2_CHECKPOINT" in result.stderr
    assert "Traceback" not in result.stderr
