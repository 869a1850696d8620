"""A worker that dies mid-job: its job is found by heartbeat age (or its dead pid) and queued again or
failed with a message; an attempt that was taken over writes nothing; /health reports all of it."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from datetime import timedelta

import pytest

from app.core.db import session_scope
from app.models import Job, JobStatus, utcnow
from app.workers import heartbeat, monitor, runner
from app.workers.context import JobLost


def _stranded(procedure_id, *, age: timedelta, attempts: int = 1, max_attempts: int = 2, stage: str = "ingest",
              cancel: bool = False, deaths: int = 0) -> int:
    """A job row as a worker killed mid-stage leaves it: running, its last heartbeat `age` ago."""
    beat = utcnow() - age
    with session_scope() as session:
        job = Job(procedure_id=procedure_id, stage=stage, status=JobStatus.running, attempts=attempts,
                  max_attempts=max_attempts, started_at=beat, heartbeat_at=beat, cancel_requested=cancel,
                  deaths=deaths)
        session.add(job)
        session.flush()
        return job.id


def _job(job_id) -> Job:
    with session_scope(write=False) as session:
        return session.get(Job, job_id)


@pytest.fixture
def no_dispatch(monkeypatch):
    """Re-queued jobs stay queued (in immediate mode dispatch would run them at once); so do those
    handed to the queue for later (a back-off)."""
    sent: list[int] = []
    monkeypatch.setattr(runner, "dispatch", sent.append)
    monkeypatch.setattr(runner, "dispatch_later", lambda job_id, delay_s: sent.append(job_id))
    return sent


def test_stale_cutoff_is_well_under_a_minute():
    assert runner.STALE_AFTER + timedelta(seconds=runner.SWEEP_INTERVAL_S) <= timedelta(seconds=45)
    assert runner.STALE_AFTER >= timedelta(seconds=5 * heartbeat.HEARTBEAT_INTERVAL_S)


def test_job_past_the_cutoff_is_requeued_and_a_fresh_one_is_left(procedure_id, no_dispatch):
    dead = _stranded(procedure_id, age=runner.STALE_AFTER + timedelta(seconds=1))
    alive = _stranded(procedure_id, age=runner.STALE_AFTER - timedelta(seconds=5))
    outcome = runner.sweep_stale()
    assert dead in outcome["requeued"] and alive not in sum(outcome.values(), [])
    assert no_dispatch == [dead]
    job = _job(dead)
    assert job.status == "queued" and job.attempts == 1
    assert job.message == ("re-queued: its worker stopped responding during attempt 1 (death 1 of at most 5); "
                           "it runs again in 10 s")
    assert _job(alive).status == "running"
    assert runner.sweep_stale()["requeued"] == []  # a second sweeper finds nothing left to take


def test_requeued_job_runs_once_and_finishes(procedure_id, fake_stage):
    ran = []
    fake_stage("fake_resume", lambda ctx: ran.append(ctx.attempt))
    job_id = _stranded(procedure_id, age=runner.STALE_AFTER * 2, stage="fake_resume")
    runner.sweep_stale()
    runner.execute_job(job_id)  # a duplicate delivery of the re-queued task
    job = _job(job_id)
    assert job.status == "done" and job.attempts == 2 and ran == [2]


def test_job_out_of_deaths_fails_with_a_message_and_can_be_retried(client, procedure_id, fake_stage, no_dispatch):
    failures = []
    fake_stage("fake_killed", lambda ctx: None, on_failure=lambda ctx, error: failures.append((ctx.job_id, error)))
    job_id = _stranded(procedure_id, age=timedelta(minutes=2), attempts=5, max_attempts=6, deaths=4,
                       stage="fake_killed")
    assert runner.sweep_stale()["failed"] == [job_id]
    job = _job(job_id)
    assert job.status == "failed" and job.finished_at is not None and job.message == "failed" and job.deaths == 5
    assert job.error.startswith("the worker process died 5 times while running this job; last seen ")
    assert failures == [(job_id, job.error)]
    assert client.post(f"/api/jobs/{job_id}/retry").status_code == 200
    job = _job(job_id)
    assert job.status == "queued" and job.deaths == 0 and no_dispatch == [job_id]


def test_cancel_asked_of_a_dead_job_is_honoured(procedure_id, no_dispatch):
    job_id = _stranded(procedure_id, age=timedelta(minutes=2), cancel=True)
    assert runner.sweep_stale()["cancelled"] == [job_id]
    assert _job(job_id).status == "cancelled" and no_dispatch == []


def _owner(job_id, pid, attempt=1, host=None):
    heartbeat._huey().put(heartbeat.owner_key(job_id),
                          {"host": host or heartbeat.host_id(), "pid": pid, "attempt": attempt})


def test_dead_local_owner_is_found_before_the_cutoff(procedure_id, no_dispatch):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    living = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        fresh = timedelta(seconds=1)
        dead = _stranded(procedure_id, age=fresh)
        alive = _stranded(procedure_id, age=fresh)
        elsewhere = _stranded(procedure_id, age=fresh)
        other_container = _stranded(procedure_id, age=fresh)  # same host name, another pid namespace
        older_attempt = _stranded(procedure_id, age=fresh, attempts=2)
        _owner(dead, gone.pid)
        _owner(alive, living.pid)
        _owner(elsewhere, gone.pid, host="another-host")
        _owner(other_container, gone.pid, host=f"{socket.gethostname()} pid:[1]")
        _owner(older_attempt, gone.pid, attempt=1)
        outcome = runner.sweep_stale()
        assert outcome["requeued"] == [dead]
        assert _job(dead).message.startswith("re-queued: its worker process is gone during attempt 1 (death 1 ")
    finally:
        living.kill()
        living.wait()


def test_zombie_owner_counts_as_dead():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # exited but not reaped yet
        with open(f"/proc/{child.pid}/stat", "rb") as f:
            if f.read().rsplit(b")", 1)[1].split()[0] == b"Z":
                break
        time.sleep(0.05)
    assert not heartbeat.pid_alive(child.pid)
    child.wait()
    assert not heartbeat.pid_alive(child.pid)
    assert heartbeat.pid_alive(os.getpid())


def test_heartbeat_is_stamped_while_the_stage_reports_nothing(procedure_id, fake_stage, monkeypatch):
    monkeypatch.setattr(heartbeat, "HEARTBEAT_INTERVAL_S", 0.05)
    seen = {}

    def run(ctx):
        started = _job(ctx.job_id).heartbeat_at
        deadline = time.monotonic() + 20
        while _job(ctx.job_id).heartbeat_at - started < timedelta(seconds=0.2) and time.monotonic() < deadline:
            time.sleep(0.05)  # no progress reports
        seen["beat"] = _job(ctx.job_id).heartbeat_at - started
        seen["owner"] = heartbeat.read_owner(ctx.job_id)

    fake_stage("fake_silent", run)
    with session_scope() as session:
        job_id = runner.enqueue(session, procedure_id, "fake_silent").id
    assert _job(job_id).status == "done"
    assert seen["beat"] >= timedelta(seconds=0.2)
    assert seen["owner"] == {"host": heartbeat.host_id(), "pid": os.getpid(), "attempt": 1}
    assert heartbeat.read_owner(job_id) is None  # removed when the attempt ends


def test_attempt_taken_over_by_a_sweeper_writes_nothing(procedure_id, fake_stage, no_dispatch, monkeypatch):
    """This worker was frozen past the cutoff (not dead): a sweeper re-queued its job. When it wakes,
    its heartbeat and its progress report both see that, and its result is dropped."""
    monkeypatch.setattr(heartbeat, "HEARTBEAT_INTERVAL_S", 0.05)
    seen = {}

    def run(ctx):
        # A zero cutoff: the sweep takes the job however recently this process stamped it.
        seen["outcome"] = runner.sweep_stale(stale_after=timedelta(0))
        deadline = time.monotonic() + 20
        while not ctx.lost and time.monotonic() < deadline:  # the heartbeat's next stamp finds no row
            time.sleep(0.02)
        seen["lost"] = ctx.lost
        seen["cancelled"] = ctx.cancelled()
        with pytest.raises(JobLost):
            ctx.progress(0.9, "late")

    fake_stage("fake_frozen", run)
    with session_scope() as session:
        job_id = runner.enqueue(session, procedure_id, "fake_frozen").id
    runner.execute_job(job_id)  # the delivery (dispatch is held back to keep the re-queued job queued)
    assert seen["outcome"]["requeued"] == [job_id] and seen["lost"] and seen["cancelled"]
    job = _job(job_id)
    assert job.status == "queued" and job.message.startswith("re-queued") and job.progress == 0.0


def test_finish_of_a_taken_attempt_is_dropped(procedure_id, fake_stage, no_dispatch):
    def run(ctx):
        with session_scope() as session:
            session.get(Job, ctx.job_id).status = JobStatus.queued  # a sweeper took it a moment ago

    fake_stage("fake_late", run)
    with session_scope() as session:
        job_id = runner.enqueue(session, procedure_id, "fake_late").id
    runner.execute_job(job_id)
    job = _job(job_id)
    assert job.status == "queued" and job.attempts == 1 and job.finished_at is None


def test_health_reports_queue_and_stale_jobs_without_ids(anon, procedure_id, no_dispatch):
    body = anon.get("/health").json()
    assert body["status"] == "ok" and body["problems"] == []
    assert body["queue"] == {"backend": "immediate", "pending": 0}
    assert body["worker"]["in_process"] and body["worker"]["alive"]
    _stranded(procedure_id, age=runner.STALE_AFTER + timedelta(seconds=3))
    response = anon.get("/health")
    body = response.json()
    assert response.status_code == 200 and body["status"] == "degraded"
    assert body["jobs"]["running"] >= 1 and body["jobs"]["stale"] >= 1
    assert body["jobs"]["newest_heartbeat_age_s"] >= runner.STALE_AFTER.total_seconds()
    assert any("without a heartbeat" in p for p in body["problems"])
    # Public: counts and ages only, no field that could name a procedure or a job.
    assert set(body) == {"status", "version", "queue", "jobs", "worker", "problems"}
    assert set(body["jobs"]) == {"queued", "running", "waiting", "stale", "newest_heartbeat_age_s"}
    assert set(body["worker"]) == {"in_process", "alive", "heartbeat_age_s"}


def test_health_knows_whether_a_separate_worker_is_alive(procedure_id, monkeypatch):
    monkeypatch.setattr(heartbeat, "WORKER_KEY", f"lesionmap:test-worker-{os.getpid()}-{time.monotonic_ns()}")
    with session_scope(write=False) as session:
        state = monitor.queue_health(session, "sqlite")
    assert state["worker"] == {"in_process": False, "alive": False, "heartbeat_age_s": None}
    heartbeat.stamp_worker()
    with session_scope(write=False) as session:
        state = monitor.queue_health(session, "sqlite")
    assert state["worker"]["alive"] and state["worker"]["heartbeat_age_s"] < 5
    heartbeat._huey().put(heartbeat.WORKER_KEY, time.time() - runner.STALE_AFTER.total_seconds() - 1)
    _stranded(procedure_id, age=timedelta(seconds=1))  # a job is running and nobody stamps: not ok
    with session_scope(write=False) as session:
        state = monitor.queue_health(session, "sqlite")
    assert not state["worker"]["alive"] and "jobs are waiting but no worker is alive" in state["problems"]


def test_worker_monitor_tick_stamps_and_sweeps(procedure_id, no_dispatch, monkeypatch):
    monkeypatch.setattr(heartbeat, "WORKER_KEY", f"lesionmap:test-worker-{os.getpid()}-{time.monotonic_ns()}")
    job_id = _stranded(procedure_id, age=runner.STALE_AFTER * 2)
    outcome = monitor.WorkerMonitor(interval=60).tick()
    assert outcome["requeued"] == [job_id] and heartbeat.worker_heartbeat_age_s() < 5
