"""/health counts the jobs of a fanned-out stage: the stage's job waits (holding no worker) while its
part jobs are queued or running, and a waiting job with no live worker is a problem."""

from __future__ import annotations

import os
import time

import pytest
from sqlmodel import select

from app.core.db import session_scope
from app.models import Job, JobStatus
from app.workers import heartbeat, monitor


@pytest.fixture
def fanned_out(procedure):
    """A tracking job waiting for two part jobs, one queued and one running; ended afterwards so that
    other tests sharing the database see no live job."""
    with session_scope() as session:
        parent = Job(procedure_id=procedure["id"], stage="tracking", status=JobStatus.waiting,
                     message="0 of 2 part jobs done")
        session.add(parent)
        session.flush()
        session.add(Job(procedure_id=procedure["id"], parent_id=parent.id, stage="tracking.prompt",
                        status=JobStatus.queued, params={"prompt_id": 1}))
        parent_id = parent.id
    yield parent_id
    with session_scope() as session:
        for job in session.exec(select(Job).where((Job.id == parent_id) | (Job.parent_id == parent_id))).all():
            job.status = JobStatus.cancelled
            session.add(job)


def _live_counts() -> dict[JobStatus, int]:
    with session_scope(write=False) as session:
        rows = session.exec(select(Job.status)).all()
    return {s: rows.count(s) for s in (JobStatus.queued, JobStatus.running, JobStatus.waiting)}


def test_health_counts_waiting_jobs(anon, fanned_out):
    body = anon.get("/health").json()
    counts = _live_counts()
    assert counts[JobStatus.waiting] >= 1
    assert body["jobs"]["waiting"] == counts[JobStatus.waiting]
    assert body["jobs"]["queued"] == counts[JobStatus.queued]
    assert set(body["jobs"]) == {"queued", "running", "waiting", "stale", "newest_heartbeat_age_s"}


def test_a_waiting_job_without_a_live_worker_is_a_problem(fanned_out, monkeypatch):
    monkeypatch.setattr(heartbeat, "WORKER_KEY", f"lesionmap:test-worker-{os.getpid()}-{time.monotonic_ns()}")
    with session_scope() as session:  # only the waiting job is left: its part was taken and ended
        for part in session.exec(select(Job).where(Job.parent_id == fanned_out)).all():
            part.status = JobStatus.done
            session.add(part)
    with session_scope(write=False) as session:
        state = monitor.queue_health(session, "sqlite")
    assert state["jobs"]["waiting"] >= 1 and not state["worker"]["alive"]
    assert "jobs are waiting but no worker is alive" in state["problems"]
