"""A worker that dies during a job is not the job's error: deaths have their own allowance
(LESIONMAP_JOB_MAX_DEATHS) and each re-queue after one waits longer, and a job that keeps killing its
worker fails with a message that says so, which the API and the procedure page show."""

from __future__ import annotations

from datetime import timedelta

import pytest

from app.core.config import get_settings
from app.core.db import session_scope
from app.models import Job, utcnow
from app.workers import runner


@pytest.fixture
def sent(monkeypatch):
    """Deliveries, now or later, as (job id, delay): the test plays the workers."""
    calls: list[tuple[int, float]] = []
    monkeypatch.setattr(runner, "dispatch", lambda job_id: calls.append((job_id, 0.0)))
    monkeypatch.setattr(runner, "dispatch_later", lambda job_id, delay_s: calls.append((job_id, delay_s)))
    return calls


def _queued(procedure_id, stage) -> int:
    with session_scope() as session:
        job = Job(procedure_id=procedure_id, stage=stage, params={}, max_attempts=get_settings().job_max_attempts)
        session.add(job)
        session.flush()
        return job.id


def _job(job_id) -> Job:
    with session_scope(write=False) as session:
        return session.get(Job, job_id)


def _dies(job_id, progress: float = 0.0, message: str = "") -> dict[str, list[int]]:
    """One attempt starts, reports, and its worker dies (its heartbeat is then past the cutoff); a sweep."""
    ctx = runner._start(job_id)
    assert ctx is not None, _job(job_id)
    if message:
        ctx.progress(progress, message)
    with session_scope() as session:
        session.get(Job, job_id).heartbeat_at = utcnow() - runner.STALE_AFTER - timedelta(seconds=1)
    return runner.sweep_stale()


def test_worker_deaths_do_not_use_up_the_attempts_for_errors(procedure_id, fake_stage, sent):
    def run(ctx):
        raise RuntimeError("boom")

    fake_stage("fake_crashy", run)
    job_id = _queued(procedure_id, "fake_crashy")
    for death in (1, 2):  # as many deaths as the job has attempts (2): it is not failed
        assert _dies(job_id)["requeued"] == [job_id]
        job = _job(job_id)
        assert job.status == "queued" and job.deaths == death and job.error is None
    runner.execute_job(job_id)  # the stage's first error: its second attempt for errors is left
    job = _job(job_id)
    assert job.status == "queued" and job.message == "retrying after an error" and job.error == "RuntimeError: boom"
    runner.execute_job(job_id)
    job = _job(job_id)
    assert job.status == "failed" and job.error == "RuntimeError: boom"
    assert job.attempts == 4 and job.deaths == 2


def test_each_death_delays_the_next_attempt_longer(procedure_id, sent):
    job_id = _queued(procedure_id, "ingest")
    base = get_settings().job_death_backoff_s
    for death in range(1, get_settings().job_max_deaths):
        before = utcnow()
        assert _dies(job_id)["requeued"] == [job_id]
        delay = base * 2 ** (death - 1)
        job = _job(job_id)
        assert sent[-1] == (job_id, delay)
        assert before + timedelta(seconds=delay) <= job.not_before <= utcnow() + timedelta(seconds=delay)
        assert job.message.endswith(f"(death {death} of at most 5); it runs again in {delay:.0f} s")
    assert [d for _, d in sent] == [10.0, 20.0, 40.0, 80.0]


def test_a_delivery_that_comes_before_the_back_off_ends_waits_it_out(procedure_id, fake_stage, sent, monkeypatch):
    ran = []
    fake_stage("fake_delayed", lambda ctx: ran.append(ctx.attempt))
    job_id = _queued(procedure_id, "fake_delayed")
    _dies(job_id)
    sent.clear()
    monkeypatch.setattr(runner, "_immediate", lambda: False)  # a worker's delivery, not the tests' inline one
    runner.execute_job(job_id)  # a duplicate delivery, at once
    [(again, delay)] = sent
    assert again == job_id and 0 < delay <= get_settings().job_death_backoff_s and ran == []
    assert _job(job_id).status == "queued"
    with session_scope() as session:
        session.get(Job, job_id).not_before = utcnow() - timedelta(seconds=1)  # the back-off is over
    runner.execute_job(job_id)
    assert ran == [2] and _job(job_id).status == "done" and _job(job_id).not_before is None


def test_a_job_that_keeps_killing_its_worker_fails_with_a_message_the_api_shows(client, procedure_id, sent):
    job_id = _queued(procedure_id, "ingest")
    for _ in range(get_settings().job_max_deaths - 1):
        assert _dies(job_id, 0.4, "frame 1200 of 45000")["requeued"] == [job_id]
    outcome = _dies(job_id, 0.4, "frame 1200 of 45000")
    assert outcome["failed"] == [job_id]
    job = _job(job_id)
    seen = f"{job.heartbeat_at:%Y-%m-%d %H:%M:%S}"
    expected = (f"the worker process died 5 times while running this job; last seen {seen} UTC at 40 % "
                "(frame 1200 of 45000) — possibly out of memory; retry to run it again")
    assert job.status == "failed" and job.error == expected and job.attempts == 5
    shown = client.get(f"/api/jobs/{job_id}").json()
    assert shown["status"] == "failed" and shown["error"] == expected and shown["deaths"] == 5
    listed = {j["id"]: j for j in client.get(f"/api/procedures/{procedure_id}/jobs").json()["data"]}
    assert listed[job_id]["error"] == expected
    retried = client.post(f"/api/jobs/{job_id}/retry").json()
    assert retried["status"] == "queued" and retried["deaths"] == 0 and retried["not_before"] is None
