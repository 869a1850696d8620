"""The job machinery with fake stages: progress, cancel, retry, failure, follow-ups, idempotent delivery."""

from __future__ import annotations

import pytest

from app.core.db import session_scope
from app.models import Job
from app.workers import runner
from app.workers.context import JobCancelled

calls: list[str] = []


@pytest.fixture(autouse=True)
def _clear_calls():
    calls.clear()


def _enqueue(procedure_id, stage, params=None) -> Job:
    with session_scope() as session:
        job = runner.enqueue(session, procedure_id, stage, params)
        job_id = job.id
    return _job(job_id)


def _job(job_id) -> Job:
    with session_scope(write=False) as session:
        job = session.get(Job, job_id)
        session.expunge(job)
        return job


def test_progress_and_engine_are_recorded(procedure_id, fake_stage):
    seen = []

    def run(ctx):
        ctx.set_engine("fake", "1.2")
        ctx.progress(0.5, "halfway")
        seen.append(_job(ctx.job_id).progress)

    fake_stage("fake_ok", run)
    job = _enqueue(procedure_id, "fake_ok", {"x": 1})
    assert seen == [0.5]
    assert job.status == "done" and job.progress == 1.0 and job.message == "halfway"
    assert (job.engine_name, job.engine_version) == ("fake", "1.2")
    assert job.attempts == 1 and job.params == {"x": 1}
    assert job.started_at and job.finished_at and job.heartbeat_at


def test_failure_is_retried_then_recorded(procedure_id, fake_stage):
    failures = []

    def run(ctx):
        raise RuntimeError("boom")

    fake_stage("fake_fail", run, on_failure=lambda ctx, err: failures.append(err))
    job = _enqueue(procedure_id, "fake_fail")
    assert job.status == "failed" and job.attempts == 2
    assert "RuntimeError: boom" in job.error
    assert len(failures) == 1


def test_transient_failure_succeeds_on_retry(procedure_id, fake_stage):
    def run(ctx):
        calls.append("try")
        if len(calls) == 1:
            raise OSError("disk hiccup")

    fake_stage("fake_flaky", run)
    job = _enqueue(procedure_id, "fake_flaky")
    assert job.status == "done" and job.attempts == 2 and calls == ["try", "try"]


def test_cancel_while_running_stops_at_next_progress(procedure_id, fake_stage):
    def run(ctx):
        with session_scope() as session:
            runner.request_cancel(session, session.get(Job, ctx.job_id))
        ctx.progress(0.3, "step")
        calls.append("after cancel")  # must not be reached

    fake_stage("fake_cancel", run)
    job = _enqueue(procedure_id, "fake_cancel")
    assert job.status == "cancelled" and calls == []


def test_cancelled_queued_job_never_runs(procedure_id, fake_stage, monkeypatch):
    fake_stage("fake_never", lambda ctx: calls.append("ran"))
    monkeypatch.setattr(runner, "dispatch", lambda job_id: None)  # keep it queued
    with session_scope() as session:
        job = runner.enqueue(session, procedure_id, "fake_never")
        runner.request_cancel(session, job)
        job_id = job.id
    monkeypatch.undo()
    runner.execute_job(job_id)  # a late delivery of the queued task
    assert _job(job_id).status == "cancelled" and calls == []


def test_duplicate_delivery_runs_once(procedure_id, fake_stage):
    fake_stage("fake_once", lambda ctx: calls.append("ran"))
    job = _enqueue(procedure_id, "fake_once")
    runner.execute_job(job.id)
    assert calls == ["ran"]


def test_retry_of_failed_job(procedure_id, fake_stage):
    state = {"fail": True}

    def run(ctx):
        if state["fail"]:
            raise ValueError("bad input")

    fake_stage("fake_retry", run)
    job = _enqueue(procedure_id, "fake_retry")
    assert job.status == "failed"
    state["fail"] = False
    with session_scope() as session:
        runner.retry(session, session.get(Job, job.id))
    job = _job(job.id)
    assert job.status == "done" and job.error is None and job.attempts == 3
    with session_scope() as session, pytest.raises(ValueError, match="only failed or cancelled"):
        runner.retry(session, session.get(Job, job.id))


def test_followups_are_enqueued(procedure_id, fake_stage):
    fake_stage("fake_second", lambda ctx: calls.append(f"second {ctx.params['n']}"))
    fake_stage("fake_first", lambda ctx: calls.append("first"), then=lambda ctx: [("fake_second", {"n": 2})])
    _enqueue(procedure_id, "fake_first")
    assert calls == ["first", "second 2"]


def test_unknown_stage_is_refused(procedure_id):
    with session_scope() as session, pytest.raises(ValueError, match="unknown stage"):
        runner.enqueue(session, procedure_id, "no_such_stage")


def test_job_api(client, procedure_id, fake_stage):
    fake_stage("fake_api", lambda ctx: ctx.progress(0.2, "x"))
    created = client.post(f"/api/procedures/{procedure_id}/jobs", json={"stage": "fake_api"})
    assert created.status_code == 201 and created.json()["status"] == "done"
    listing = client.get(f"/api/procedures/{procedure_id}/jobs").json()
    assert [j["stage"] for j in listing["data"]] == ["fake_api"]
    bad = client.post(f"/api/procedures/{procedure_id}/jobs", json={"stage": "nope"})
    assert bad.status_code == 422 and "unknown stage" in bad.json()["detail"]
    assert client.post(f"/api/jobs/{created.json()['id']}/cancel").status_code == 409
    assert client.get("/api/jobs/999999").status_code == 404


def test_job_cancelled_exception_is_not_a_failure():
    assert not issubclass(JobCancelled, RuntimeError)


def test_pipeline_cancellation_errors_count_as_cancel(procedure_id, fake_stage):
    class PipelineCancelled(RuntimeError):
        pass

    def run(ctx):
        with session_scope() as session:
            runner.request_cancel(session, session.get(Job, ctx.job_id))
        if ctx.cancelled():
            raise PipelineCancelled("stopped between frames")

    fake_stage("fake_pipeline_cancel", run)
    job = _enqueue(procedure_id, "fake_pipeline_cancel")
    assert job.status == "cancelled" and job.attempts == 1 and job.error is None
