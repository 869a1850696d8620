"""The embedded topology for real: `serve --no-worker` and `lesionmap worker` as separate processes
on loopback, sharing the SQLite database and the SQLite huey queue; and `serve`'s own worker killed
with SIGKILL mid-job, restarted, and finishing the job as an uninterrupted run does."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.utils.videos import write_panning_video, write_video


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
BACKENDS = ["sqlite", pytest.param("redis", marks=pytest.mark.skipif(
    not REDIS_URL, reason="no loopback Redis (scripts/test.sh starts one when redis-server is installed)"))]


def _queue_and_doctor(env, backend: str, name: str) -> None:
    """Point `env` at the queue backend and create the doctor@example.org physician through the CLI."""
    env["LESIONMAP_QUEUE_BACKEND"] = backend
    if backend == "redis":
        env["LESIONMAP_REDIS_URL"] = REDIS_URL
    created = subprocess.run([sys.executable, "-m", "app.cli", "createuser", "doc@example.org",
                              "--password-stdin", "--name", name], input="s3cret-pass\n", text=True,
                             env=env, capture_output=True, timeout=120)
    assert created.returncode == 0, created.stderr


@pytest.mark.parametrize("backend", BACKENDS)
def test_separate_worker_takes_jobs_from_the_queue(env, tmp_path, backend):
    _queue_and_doctor(env, backend, "Dr W")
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


def _children(pid: int) -> set[int]:
    """Child pids of a process, over all its threads (serve's supervisor thread forks the worker)."""
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            found.update(int(c) for c in (task / "children").read_text().split())
        except OSError:
            pass
    return found


def _jobs(client, procedure_id) -> dict[str, dict]:
    return {j["stage"]: j for j in client.get(f"/api/procedures/{procedure_id}/jobs").json()["data"]}


def _topology(client, procedure_id) -> dict:
    """Everything the topology stage produced that the API shows, less ids and times."""
    base = f"/api/procedures/{procedure_id}/topology"
    run = client.get(base).json()
    run.pop("procedure_id"), run.pop("created_at")
    return {"run": run, "nodes": client.get(f"{base}/nodes").json(),
            "assignments": client.get(f"{base}/assignments").json(),
            "revisits": client.get(f"{base}/revisits", params={"limit": 5000}).json(),
            "growth": client.get(f"{base}/growth").json()}


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="finds serve's worker through /proc")
@pytest.mark.parametrize("backend", BACKENDS)
def test_worker_killed_mid_job_is_restarted_and_the_job_finishes_as_uninterrupted(env, tmp_path, backend):
    _queue_and_doctor(env, backend, "Dr K")
    port = _free_port()
    log_path = tmp_path / "serve.log"
    with log_path.open("w") as log:
        server = _cli(["serve", "--port", str(port)], env, stdout=log, stderr=subprocess.STDOUT, text=True)
    try:
        base = f"http://127.0.0.1:{port}"
        _wait_for(lambda: httpx.get(f"{base}/health").status_code == 200, what="the server")
        client = httpx.Client(base_url=base, timeout=30)
        client.headers["X-CSRF-Token"] = client.post(
            "/api/login", json={"email": "doc@example.org", "password": "s3cret-pass"}).json()["csrf_token"]
        video = write_panning_video(tmp_path / "pan.mp4", frames=600, size=(160, 120)).read_bytes()

        def upload() -> int:
            response = client.post("/api/procedures", params={"filename": "pan.mp4"}, content=video)
            assert response.status_code == 201, response.text
            return response.json()["procedure"]["id"]

        # The reference: the same video, uninterrupted, as the first topology run of a fresh worker
        # (as the re-run below is), so that only the kill differs between the two.
        reference = upload()
        done = _wait_for(lambda: (j := _jobs(client, reference).get("topology")) and j["status"] == "done" and j,
                         timeout=180, what="the reference topology job")
        assert done["attempts"] == 1
        first_worker = _wait_for(lambda: _children(server.pid), what="serve's worker")
        assert len(first_worker) == 1

        killed = upload()
        _wait_for(lambda: (j := _jobs(client, killed).get("topology")) and j["status"] == "running"
                  and j["progress"] >= 0.1, timeout=180, what="the topology job to be under way")
        killed_at = time.monotonic()
        os.kill(first_worker.pop(), signal.SIGKILL)
        requeued = _wait_for(lambda: ((j := _jobs(client, killed)["topology"])["status"] != "running" or
                                      j["attempts"] == 2) and j, timeout=90, what="the killed job to be found")
        detected_s = time.monotonic() - killed_at
        job = _wait_for(lambda: (j := _jobs(client, killed)["topology"])["status"] in ("done", "failed") and j,
                        timeout=180, what="the re-queued job to finish")
        finished_s = time.monotonic() - killed_at
        print(f"\nkilled worker: job found after {detected_s:.1f} s ({requeued['status']}: "
              f"{requeued['message']!r}), done {finished_s:.1f} s after the kill")
        assert job["status"] == "done", job
        assert job["attempts"] == 2 and job["error"] is None
        assert detected_s < 60
        assert len(_children(server.pid)) == 1  # serve started a new worker
        assert _topology(client, killed) == _topology(client, reference)
        health = httpx.get(f"{base}/health").json()
        assert health["status"] == "ok", health
        assert health["worker"]["alive"] and health["jobs"]["stale"] == 0
    finally:
        server.terminate()
        try:
            server.wait(timeout=15)
        except subprocess.TimeoutExpired:
            server.kill()
    assert "exited with status -9; starting it again" in log_path.read_text()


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


DATABASE_SERVER = os.environ.get("LESIONMAP_TEST_DATABASE_URL")
TERMINAL = {"done", "failed", "cancelled"}
# What each procedure runs once its boxes are tracked (scale-out fans some of them out into parts).
STAGES_RUN = {"ingest", "topology", "tracking", "local3d", "identity"}


def _synth(out: Path, seed: int) -> Path:
    from app.synth import SynthConfig, generate

    generate(SynthConfig(frames=240, width=160, height=140, lesions=3, seed=seed, speed="fast"), out)
    return out


def _login(base: str) -> httpx.Client:
    client = httpx.Client(base_url=base, timeout=60)
    client.headers["X-CSRF-Token"] = client.post(
        "/api/login", json={"email": "doc@example.org", "password": "s3cret-pass"}).json()["csrf_token"]
    return client


def _all_jobs(client, pid) -> list[dict]:
    return client.get(f"/api/procedures/{pid}/jobs").json()["data"]


def _settled(client, pids, stages) -> dict[int, list[dict]] | None:
    jobs = {pid: _all_jobs(client, pid) for pid in pids}
    for rows in jobs.values():
        if not stages <= {j["stage"] for j in rows} or any(j["status"] not in TERMINAL for j in rows):
            return None
    return jobs


def _analyse(base: str, cases: list[Path]) -> tuple[list[dict], dict[int, list[dict]]]:
    """Upload every case at once, then (after Layer 1) import its VOC boxes and track them; returns
    each procedure's lesion record and every job, once all have finished."""
    client = _login(base)
    pids = []
    for case in cases:
        response = client.post("/api/procedures", params={"filename": "video.mp4"},
                               content=(case / "video.mp4").read_bytes())
        assert response.status_code == 201, response.text
        pids.append(response.json()["procedure"]["id"])
    _wait_for(lambda: _settled(client, pids, {"ingest", "topology"}), timeout=300, what="Layer 1")
    for pid, case in zip(pids, cases, strict=True):
        files = [("files", (p.name, p.read_bytes(), "text/xml")) for p in sorted((case / "voc").glob("*.xml"))]
        imported = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
        assert imported.status_code == 201 and imported.json()["prompts_created"] >= 2, imported.text
        assert client.post(f"/api/procedures/{pid}/tracking", json={}).status_code == 202
    jobs = _wait_for(lambda: _settled(client, pids, STAGES_RUN), timeout=600, what="Layers 2-4")
    records = [client.get(f"/api/procedures/{pid}/record").json() for pid in pids]
    return records, jobs


def _comparable(record: dict) -> dict:
    """A lesion record less what differs between two deployments by design: times, the run's job id,
    and row numbering (ids are the database's; tracks of two procedures tracked at once interleave).
    Track and prompt ids become their rank within the record, which keeps every reference between
    tracks, pairs and lesions (a lesion is named by its first track)."""
    import re

    tracks = [t for lesion in record["lesions"] for t in lesion["tracks"]]
    track_no = {t: i + 1 for i, t in enumerate(sorted({t["track_id"] for t in tracks}))}
    prompt_no = {p: i + 1 for i, p in enumerate(sorted({t["prompt"]["id"] for t in tracks if t["prompt"]}))}

    def walk(value, key=None):
        if isinstance(value, dict):
            return {k: walk(prompt_no.get(v, v) if (key == "prompt" and k == "id") else v, k)
                    for k, v in value.items() if not k.endswith("_at") and k not in {"run_id", "stage_times", "time"}}
        if isinstance(value, list):
            return [walk(v, key) for v in value]
        if key in {"track_id", "lesion_id", "a", "b"} and isinstance(value, int):
            return track_no.get(value, value)
        if isinstance(value, str):  # image URLs, and a pair's reason naming tracks
            value = re.sub(r"/api/tracks/(\d+)/", lambda m: f"/api/tracks/#{track_no.get(int(m[1]))}/", value)
            return re.sub(r"\b(track|tracks|matches|with|and) (\d+)\b",
                          lambda m: f"{m[1]} #{track_no.get(int(m[2]))}", value)
        return value

    return walk(record)


def _starts(log_text: str) -> list[int]:
    import re

    return [int(m) for m in re.findall(r"job (\d+) \(\S+\) of procedure \d+: attempt \d+ starts", log_text)]


@pytest.mark.slow
@pytest.mark.skipif(not (REDIS_URL and DATABASE_SERVER),
                    reason="needs PostgreSQL and Redis on loopback (scripts/test-scaleout.sh starts both)")
def test_two_workers_on_postgresql_and_redis_give_the_records_of_one_sqlite_process(env, tmp_path):
    import redis

    from tests.conftest import new_database

    cases = [_synth(tmp_path / f"case{seed}", seed) for seed in (3, 4)]

    # The reference: one `serve` with its own worker running one job at a time, on SQLite (database
    # and queue). The scale-out's workers run one job per CPU each (the default).
    _queue_and_doctor(env, "sqlite", "Dr S")
    port = _free_port()
    server = _cli(["serve", "--port", str(port)], {**env, "LESIONMAP_WORKER_THREADS": "1"},
                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for(lambda: httpx.get(f"http://127.0.0.1:{port}/health").status_code == 200, what="the server")
        started = time.monotonic()
        reference, _ = _analyse(f"http://127.0.0.1:{port}", cases)
        one_s = time.monotonic() - started
    finally:
        server.terminate()
        server.wait(timeout=30)

    # Scale-out: PostgreSQL, Redis, the web app alone, and two workers.
    redis.Redis.from_url(REDIS_URL).flushdb()
    scale = {**env, "LESIONMAP_DATA_DIR": str(tmp_path / "scale"), "LESIONMAP_DATABASE_URL": new_database(DATABASE_SERVER)}
    _queue_and_doctor(scale, "redis", "Dr P")
    port = _free_port()
    server = _cli(["serve", "--no-worker", "--port", str(port)], scale, stdout=subprocess.DEVNULL,
                  stderr=subprocess.DEVNULL)
    logs = [tmp_path / f"worker{i}.log" for i in (1, 2)]
    workers = []
    try:
        for path in logs:
            with path.open("w") as log:
                workers.append(_cli(["worker"], scale, stdout=log, stderr=subprocess.STDOUT))
        _wait_for(lambda: httpx.get(f"http://127.0.0.1:{port}/health").status_code == 200, what="the server")
        started = time.monotonic()
        records, jobs = _analyse(f"http://127.0.0.1:{port}", cases)
        two_s = time.monotonic() - started
        health = httpx.get(f"http://127.0.0.1:{port}/health").json()
    finally:
        for proc in (*workers, server):
            proc.terminate()
        for proc in (*workers, server):
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
    every = [j for rows in jobs.values() for j in rows]
    print(f"\n{len(every)} jobs on two procedures: one SQLite process {one_s:.1f} s, "
          f"two workers on PostgreSQL + Redis {two_s:.1f} s")
    assert [j for j in every if j["status"] != "done"] == []
    # A fanned-out stage's job runs twice (to fan out, then to join); every other job, parts included, once.
    fanned = {j["parent_id"] for j in every if j["parent_id"] is not None}
    assert {j["stage"] for j in every if j["id"] in fanned} == {"tracking", "local3d"}
    assert [j for j in every if j["attempts"] != 1 + (j["id"] in fanned)] == []
    starts = [_starts(path.read_text()) for path in logs]
    assert sorted(starts[0] + starts[1]) == sorted([j["id"] for j in every] + list(fanned))
    # The parts of one procedure's stage went to both workers.
    shared = [(j["stage"], j["procedure_id"]) for j in every if j["id"] in fanned
              and all(any(p["id"] in ids for p in every if p["parent_id"] == j["id"]) for ids in starts)]
    print(f"stages whose parts both workers ran: {shared}")
    assert shared, f"no stage's parts were shared: {starts}"
    assert health["jobs"]["stale"] == 0 and health["worker"]["alive"], health
    (tmp_path / "records.json").write_text(json.dumps({"scale": records, "reference": reference}))
    differences = [d for r, ref in zip(records, reference, strict=True)
                   for d in _differences(_comparable(r), _comparable(ref))]
    assert differences == []


def _differences(a, b, path: str = "") -> list[str]:
    """Where two JSON values differ, as paths (the first 20)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}.{k}: only in one" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += _differences(a[k], b[k], f"{path}.{k}")
        return out[:20]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _differences(x, y, f"{path}[{i}]")][:20]
    return [] if a == b else [f"{path}: {str(a)[:80]} != {str(b)[:80]}"]
