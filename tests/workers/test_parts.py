"""Fan-out: a stage's job splits into part jobs that any worker takes, waits for them holding no
worker, and joins them; cancel, retry, progress and a dead worker's parts across the fan-out."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlmodel import select

from app.core.config import get_settings
from app.core.db import session_scope
from app.models import Job, JobStatus, utcnow
from app.stages import PART_STAGES, STAGES, Stage
from app.workers import runner
from app.workers.context import PARTS_SHARE

log: list[tuple] = []


@pytest.fixture
def fan_out():
    """A stage `fan` with one part per item of params["items"]; a part whose item is in `failing` fails."""
    log.clear()
    failing: set[str] = set()

    def parts(ctx):
        return [{"item": item} for item in ctx.params.get("items", [])]

    def run_part(ctx):
        ctx.set_engine("fake-part", "7")
        ctx.progress(0.5, "half")
        if ctx.params["item"] in failing:
            raise RuntimeError(f"part {ctx.params['item']} broke")
        log.append(("part", ctx.params["item"], ctx.parent_id))

    def join(ctx, done):
        ctx.set_engine(done[0].engine_name, done[0].engine_version)
        log.append(("join", [p.params["item"] for p in done]))

    def then(ctx):
        log.append(("then", ctx.job_id))
        return []

    PART_STAGES["fan.part"] = Stage("fan.part", run_part)
    STAGES["fan"] = Stage("fan", then=then, parts=parts, part="fan.part", join=join)
    yield failing
    STAGES.pop("fan")
    PART_STAGES.pop("fan.part")


@pytest.fixture
def queued(monkeypatch):
    """Dispatch collects job ids instead of running them: the test plays the workers."""
    ids: list[int] = []
    monkeypatch.setattr(runner, "dispatch", ids.append)
    return ids


def _job(job_id) -> Job:
    with session_scope(write=False) as session:
        return session.get(Job, job_id)


def _parts(job_id) -> list[Job]:
    with session_scope(write=False) as session:
        return list(session.exec(select(Job).where(Job.parent_id == job_id).order_by(Job.id)).all())


def _enqueue(procedure_id, params) -> int:
    with session_scope() as session:
        return runner.enqueue(session, procedure_id, "fan", params).id


def test_parts_run_then_the_join_then_the_followups(procedure_id, fan_out):
    job_id = _enqueue(procedure_id, {"items": ["a", "b", "c"]})
    job, parts = _job(job_id), _parts(job_id)
    assert [p.stage for p in parts] == ["fan.part"] * 3 and [p.params for p in parts] == [
        {"item": "a"}, {"item": "b"}, {"item": "c"}]
    assert all(p.status == "done" and p.attempts == 1 and p.procedure_id == procedure_id for p in parts)
    assert log == [("part", "a", job_id), ("part", "b", job_id), ("part", "c", job_id),
                   ("join", ["a", "b", "c"]), ("then", job_id)]
    assert job.status == "done" and job.progress == 1.0 and job.error is None
    assert (job.engine_name, job.engine_version) == ("fake-part", "7")
    assert job.attempts == 2  # the fan-out and the join


def test_no_parts_is_done_at_once(procedure_id, fan_out):
    job_id = _enqueue(procedure_id, {"items": []})
    assert _job(job_id).status == "done" and _parts(job_id) == []
    assert log == [("then", job_id)]


def test_the_job_waits_holding_no_worker_and_parts_move_its_progress(procedure_id, fan_out, queued):
    job_id = _enqueue(procedure_id, {"items": ["a", "b"]})
    runner.execute_job(queued.pop(0))
    job = _job(job_id)
    assert job.status == "waiting" and job.message == "0 of 2 part jobs done"
    part_ids = [p.id for p in _parts(job_id)]
    assert queued == part_ids  # the parts are on the queue for any worker
    runner.execute_job(queued.pop(0))
    job = _job(job_id)
    assert job.status == "waiting" and job.progress == pytest.approx(PARTS_SHARE * 0.5)
    assert job.message == "1 of 2 part jobs done"
    runner.execute_job(queued.pop(0))
    assert _job(job_id).status == "queued" and queued == [job_id]  # queued again, to join
    runner.execute_job(queued.pop(0))
    assert _job(job_id).status == "done" and log[-2:] == [("join", ["a", "b"]), ("then", job_id)]


def test_a_failed_part_fails_the_job_and_a_retry_reruns_only_it(procedure_id, fan_out, queued):
    fan_out.add("b")
    job_id = _enqueue(procedure_id, {"items": ["a", "b", "c"]})
    runner.execute_job(queued.pop(0))
    while queued:
        runner.execute_job(queued.pop(0))  # b is retried once, then fails
    job, parts = _job(job_id), _parts(job_id)
    assert [p.status for p in parts] == ["done", "failed", "done"] and parts[1].attempts == 2
    assert job.status == "failed" and job.error == "1 of 3 part jobs failed; the first: RuntimeError: part b broke"
    assert not any(entry[0] == "join" for entry in log)

    fan_out.clear()
    with session_scope() as session:
        job = runner.retry(session, session.get(Job, job_id))
        assert job.status == "waiting"
    assert queued == [parts[1].id]
    while queued:
        runner.execute_job(queued.pop(0))
    assert _job(job_id).status == "done"
    assert [entry for entry in log if entry[0] == "part"] == [("part", "a", job_id), ("part", "c", job_id),
                                                              ("part", "b", job_id)]
    assert ("join", ["a", "b", "c"]) in log


def test_retrying_a_failed_part_reopens_its_job(procedure_id, fan_out, queued):
    fan_out.add("a")
    job_id = _enqueue(procedure_id, {"items": ["a"]})
    while queued:
        runner.execute_job(queued.pop(0))
    assert _job(job_id).status == "failed"
    fan_out.clear()
    with session_scope() as session:
        runner.retry(session, session.get(Job, _parts(job_id)[0].id))
    assert _job(job_id).status == "waiting"
    while queued:
        runner.execute_job(queued.pop(0))
    assert _job(job_id).status == "done"


def test_cancel_of_a_waiting_job_cancels_its_parts(procedure_id, fan_out, queued):
    job_id = _enqueue(procedure_id, {"items": ["a", "b", "c"]})
    runner.execute_job(queued.pop(0))
    runner.execute_job(queued.pop(0))  # a is done; b and c are still queued
    with session_scope() as session:
        job = runner.request_cancel(session, session.get(Job, job_id))
        assert job.status == "cancelled"
    assert [p.status for p in _parts(job_id)] == ["done", "cancelled", "cancelled"]
    for part_id in queued:  # their queue messages are delivered, and do nothing
        runner.execute_job(part_id)
    assert [p.status for p in _parts(job_id)] == ["done", "cancelled", "cancelled"]
    assert log == [("part", "a", job_id)]

    queued.clear()
    with session_scope() as session:
        runner.retry(session, session.get(Job, job_id))
    while queued:
        runner.execute_job(queued.pop(0))
    assert _job(job_id).status == "done" and ("join", ["a", "b", "c"]) in log


def test_a_running_part_stops_at_its_next_report_when_its_job_is_cancelled(procedure_id, fan_out, queued):
    job_id = _enqueue(procedure_id, {"items": ["a"]})
    runner.execute_job(queued.pop(0))

    def cancel_then_report(ctx):
        with session_scope() as session:
            runner.request_cancel(session, session.get(Job, job_id))
        assert _job(job_id).status == "waiting"  # until its running part has stopped
        ctx.progress(0.9, "still going")

    PART_STAGES["fan.part"] = Stage("fan.part", cancel_then_report)
    runner.execute_job(queued.pop(0))
    assert _parts(job_id)[0].status == "cancelled" and _job(job_id).status == "cancelled"
    assert queued == []


def test_a_part_whose_worker_died_too_often_fails_its_job(procedure_id, fan_out, queued):
    job_id = _enqueue(procedure_id, {"items": ["a", "b"]})
    runner.execute_job(queued.pop(0))
    a, b = _parts(job_id)
    runner.execute_job(queued.pop(0))  # a done
    beat = utcnow() - timedelta(minutes=5)
    with session_scope() as session:  # b as a worker killed mid-part, for the last death it is allowed, leaves it
        row = session.get(Job, b.id)
        row.status, row.attempts, row.started_at, row.heartbeat_at = JobStatus.running, 1, beat, beat
        row.deaths = get_settings().job_max_deaths - 1
    outcome = runner.sweep_stale()
    assert outcome["failed"] == [b.id]
    job = _job(job_id)
    assert job.status == "failed" and job.error.startswith(
        "1 of 2 part jobs failed; the first: the worker process died 5 times while running this job; last seen ")
    assert job.error.endswith("possibly out of memory; retry to run it again")


def test_a_waiting_job_left_behind_by_a_dead_worker_is_moved_on_by_the_sweep(procedure_id, fan_out, queued):
    job_id = _enqueue(procedure_id, {"items": ["a"]})
    runner.execute_job(queued.pop(0))
    part_id = queued.pop(0)
    with session_scope() as session:  # the part ended, and its worker died before it settled the job
        row = session.get(Job, part_id)
        row.status, row.finished_at = JobStatus.done, utcnow()
    assert _job(job_id).status == "waiting"
    runner.sweep_stale()
    assert _job(job_id).status == "queued" and queued == [job_id]


def test_part_stages_cannot_be_enqueued(procedure_id, fan_out):
    with session_scope() as session, pytest.raises(ValueError, match="unknown stage"):
        runner.enqueue(session, procedure_id, "fan.part", {"item": "a"})


def test_tracking_fans_out_per_prompt_and_a_waiting_job_counts_as_under_way(client, tmp_path, queued):
    """The real tracking stage, workers played by the test: one part per prompt, a second tracking
    request is refused while the first waits, and deleting the procedure cancels the waiting job."""
    from tests.utils.videos import blob_box, write_blob_video

    video = write_blob_video(tmp_path / "blob.mp4", frames=30)
    pid = client.post("/api/procedures", params={"filename": "blob.mp4"}, content=video.read_bytes()
                      ).json()["procedure"]["id"]
    while queued:  # ingest, then topology
        runner.execute_job(queued.pop(0))
    for frame in (3, 20):
        assert client.post(f"/api/procedures/{pid}/prompts", json={"frame": frame, "box": blob_box(frame)}
                           ).status_code == 201
    job_id = client.post(f"/api/procedures/{pid}/tracking", json={}).json()["id"]
    runner.execute_job(queued.pop(0))
    parts = _parts(job_id)
    assert _job(job_id).status == "waiting" and [p.stage for p in parts] == ["tracking.prompt"] * 2
    runner.execute_job(queued.pop(0))  # one prompt tracked
    listed = {j["id"]: j for j in client.get(f"/api/procedures/{pid}/jobs").json()["data"]}
    assert listed[job_id]["status"] == "waiting" and listed[parts[0].id]["parent_id"] == job_id
    assert listed[job_id]["progress"] == pytest.approx(PARTS_SHARE / 2)
    assert client.post(f"/api/procedures/{pid}/tracking", json={}).status_code == 409
    assert client.delete(f"/api/procedures/{pid}").status_code == 204
    assert _job(job_id).status == "cancelled"
    assert [p.status for p in _parts(job_id)] == ["done", "cancelled"]
