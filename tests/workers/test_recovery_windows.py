"""A worker killed with SIGKILL at the points between a job's work and its bookkeeping: after the stage
ran and before its outcome is written, and after the job is marked done and before the stages that
follow it are queued. A real worker process (this suite's database, a SQLite queue) runs a job and is
killed there by the fault hook (app/workers/faults.py); this process then sweeps, as the next worker
would."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import pytest
from sqlmodel import select

from app.core.config import get_settings
from app.core.db import session_scope
from app.models import Job, JobStatus, utcnow
from app.workers import faults, heartbeat, runner
from app.workers.queue import build_huey

REPO = Path(__file__).resolve().parents[2]
STAGE = "fake_window"
# The worker: the stage computes, reports 100 % and asks for identity; then it is killed at a point.
WORKER = f"""
import sys
from app.stages import STAGES, Stage
from app.workers import runner
STAGES[{STAGE!r}] = Stage({STAGE!r}, run=lambda ctx: ctx.progress(1.0, "computed"),
                          then=lambda ctx: [("identity", {{}})])
runner.execute_job(int(sys.argv[1]))
"""


@pytest.fixture
def queue(monkeypatch):
    """The SQLite queue the worker process records its job's owner in, read by this process's sweep."""
    shared = build_huey(get_settings().model_copy(update={"queue_backend": "sqlite"}))
    monkeypatch.setattr(heartbeat, "_huey", lambda: shared)
    return shared


@pytest.fixture
def sent(monkeypatch):
    ids: list[int] = []
    monkeypatch.setattr(runner, "dispatch", ids.append)
    monkeypatch.setattr(runner, "dispatch_later", lambda job_id, delay_s: ids.append(job_id))
    return ids


@pytest.fixture
def window_stage(fake_stage):
    """The same stage in this process, for the sweep to ask what follows it."""
    fake_stage(STAGE, lambda ctx: ctx.progress(1.0, "computed"), then=lambda ctx: [("identity", {})])


def _queued_job(procedure_id) -> int:
    with session_scope() as session:
        job = Job(procedure_id=procedure_id, stage=STAGE, params={}, max_attempts=2)
        session.add(job)
        session.flush()
        return job.id


def _killed_worker(job_id: int, point: str) -> None:
    env = {**os.environ, "LESIONMAP_QUEUE_BACKEND": "sqlite", faults.KILL_AT_ENV: point,
           "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", WORKER, str(job_id)], env=env, cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]


def _job(job_id) -> Job:
    with session_scope(write=False) as session:
        return session.get(Job, job_id)


def _identity_jobs(procedure_id) -> list[Job]:
    with session_scope(write=False) as session:
        return list(session.exec(select(Job).where(Job.procedure_id == procedure_id, Job.stage == "identity")).all())


def test_a_worker_killed_after_the_stage_and_before_its_outcome_is_found_dead_at_once(
        procedure_id, queue, sent, window_stage):
    job_id = _queued_job(procedure_id)
    _killed_worker(job_id, faults.BEFORE_OUTCOME)
    job = _job(job_id)
    assert job.status == "running" and job.progress == 1.0  # the part that sat at 100 % for 33 s
    assert utcnow() - job.heartbeat_at < runner.STALE_AFTER  # so only its owner record can tell
    outcome = runner.sweep_stale()
    assert outcome["requeued"] == [job_id] and sent == [job_id]
    assert _job(job_id).message.startswith("re-queued: its worker process is gone during attempt 1")
    runner.execute_job(job_id)  # the next worker
    assert _job(job_id).status == "done" and _job(job_id).attempts == 2


def test_a_worker_killed_after_done_and_before_the_follow_ups_leaves_them_to_the_sweep(
        procedure_id, queue, sent, window_stage):
    job_id = _queued_job(procedure_id)
    _killed_worker(job_id, faults.AFTER_DONE)
    assert _job(job_id).status == "done" and _identity_jobs(procedure_id) == []
    outcome = runner.sweep_stale()  # the owner record names a dead process: no need to wait
    [identity] = _identity_jobs(procedure_id)
    assert identity.status == "queued" and sent == [identity.id] and outcome["followed_up"] == [job_id]
    assert not _job(job_id).followups_pending
    assert runner.sweep_stale()["followed_up"] == [] and len(_identity_jobs(procedure_id)) == 1


def test_follow_ups_created_and_never_handed_to_the_queue_are_handed_over_once(
        procedure_id, queue, sent, window_stage):
    job_id = _queued_job(procedure_id)
    _killed_worker(job_id, faults.AFTER_FOLLOWUPS_CREATED)
    [identity] = _identity_jobs(procedure_id)  # its row is there; its delivery is not
    assert runner.sweep_stale()["followed_up"] == [job_id]
    assert _identity_jobs(procedure_id) == [identity] and sent == [identity.id]
    assert not _job(job_id).followups_pending


def test_an_open_outbox_of_a_live_worker_is_left_until_the_cutoff(procedure_id, sent, window_stage):
    """A worker elsewhere (no owner record here) that marked a job done a moment ago is queuing its
    follow-ups: the sweep leaves them to it, and takes them over once the job ended before the cutoff."""
    with session_scope() as session:
        job = Job(procedure_id=procedure_id, stage=STAGE, params={}, status=JobStatus.done, attempts=1,
                  finished_at=utcnow(), followups_pending=True)
        session.add(job)
        session.flush()
        job_id = job.id
    assert runner.sweep_stale()["followed_up"] == [] and _identity_jobs(procedure_id) == []
    with session_scope() as session:
        session.get(Job, job_id).finished_at = utcnow() - runner.STALE_AFTER - timedelta(seconds=1)
    assert runner.sweep_stale()["followed_up"] == [job_id] and len(_identity_jobs(procedure_id)) == 1


def test_a_stage_that_finishes_normally_leaves_no_outbox_open(procedure_id, sent, window_stage):
    with session_scope() as session:
        job_id = runner.enqueue(session, procedure_id, STAGE).id
    runner.execute_job(job_id)
    job = _job(job_id)
    assert job.status == "done" and not job.followups_pending and heartbeat.read_owner(job_id) is None
    assert [j.id for j in _identity_jobs(procedure_id)] == sent[1:]
