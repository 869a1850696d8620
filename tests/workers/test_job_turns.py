"""When a queued job may start on a worker running several jobs at once: one whole-video stage
(Layer 1) at a time per process, since two would double its peak memory; a stage that reads another's
results not while that one is being built; and a follow-up not twice. A job that must wait goes back to
the queue, still queued; in immediate mode it runs at once."""

from __future__ import annotations

import threading
import time

import pytest
from sqlmodel import select

from app.core.db import session_scope
from app.models import Job
from app.workers import runner


@pytest.fixture
def stages(procedure_id, fake_stage, monkeypatch):
    monkeypatch.setattr(runner, "dispatch", lambda job_id: None)  # the test plays the job threads
    spans: dict[str, list[tuple[float, float]]] = {"whole": [], "other": []}
    inside = threading.Event()

    def stage(kind, hold):
        def run(ctx):
            start = time.monotonic()
            inside.set()
            time.sleep(hold)
            spans[kind].append((start, time.monotonic()))
        return run

    fake_stage("fake_whole", stage("whole", 0.6), whole_video=True)
    fake_stage("fake_other", stage("other", 0.3))
    with session_scope() as session:
        ids = [runner.enqueue(session, procedure_id, name).id for name in ("fake_whole", "fake_whole", "fake_other")]
    return ids, spans, inside


def _stages(session, procedure_id) -> list[str]:
    return [j.stage for j in session.exec(select(Job).where(Job.procedure_id == procedure_id).order_by(Job.id))]


def _status(job_id):
    with session_scope(write=False) as session:
        return session.get(Job, job_id).status


def test_a_second_whole_video_job_goes_back_to_the_queue_and_others_run_beside_the_first(stages, monkeypatch):
    ids, spans, inside = stages
    later = []
    monkeypatch.setattr(runner, "_immediate", lambda: False)  # a real queue delivers it again
    monkeypatch.setattr(runner, "dispatch_later", lambda job_id, delay_s: later.append((job_id, delay_s)))
    first = threading.Thread(target=runner.execute_job, args=(ids[0],))
    first.start()
    assert inside.wait(10)
    runner.execute_job(ids[1])  # returns at once: this process's turn is taken
    assert later == [(ids[1], runner.RETRY_LATER_S)] and _status(ids[1]) == "queued"
    runner.execute_job(ids[2])  # runs beside the first
    assert first.is_alive()
    first.join(30)
    runner.execute_job(ids[1])  # delivered again
    (a0, a1), (b0, b1) = sorted(spans["whole"])
    assert b0 >= a1
    ((c0, c1),) = spans["other"]
    assert c0 < a1
    assert [_status(i) for i in ids] == ["done"] * 3


def test_in_immediate_mode_a_whole_video_job_waits_its_turn(stages):
    ids, spans, inside = stages
    first = threading.Thread(target=runner.execute_job, args=(ids[0],))
    first.start()
    assert inside.wait(10)
    runner.execute_job(ids[1])
    first.join(30)
    (a0, a1), (b0, b1) = sorted(spans["whole"])
    assert b0 >= a1
    assert [_status(i) for i in ids[:2]] == ["done"] * 2


def test_a_stage_waits_while_one_it_reads_is_being_built(procedure_id, fake_stage, monkeypatch):
    later, ran = [], []
    monkeypatch.setattr(runner, "dispatch", lambda job_id: None)
    monkeypatch.setattr(runner, "_immediate", lambda: False)
    monkeypatch.setattr(runner, "dispatch_later", lambda job_id, delay_s: later.append(job_id))
    fake_stage("fake_input", lambda ctx: ran.append("input"))
    fake_stage("fake_reader", lambda ctx: ran.append("reader"), waits_for=("fake_input",))
    with session_scope() as session:
        built = runner.enqueue(session, procedure_id, "fake_input").id
        reader = runner.enqueue(session, procedure_id, "fake_reader").id
    runner.execute_job(reader)
    assert later == [reader] and ran == [] and _status(reader) == "queued"
    runner.execute_job(built)
    runner.execute_job(reader)  # delivered again: its input is done now
    assert ran == ["input", "reader"] and _status(reader) == "done"


def test_a_follow_up_already_queued_is_not_queued_again(procedure_id, fake_stage, monkeypatch):
    monkeypatch.setattr(runner, "dispatch", lambda job_id: None)
    fake_stage("fake_reader", lambda ctx: None)
    fake_stage("fake_input", lambda ctx: None, then=lambda ctx: [("fake_reader", {})])
    with session_scope() as session:
        first = runner.enqueue(session, procedure_id, "fake_input").id
        runner.enqueue(session, procedure_id, "fake_reader")
    runner.execute_job(first)  # its follow-up is queued already and will read what it saved
    with session_scope(write=False) as session:
        assert _stages(session, procedure_id) == ["fake_input", "fake_reader"]
    with session_scope() as session:
        second = runner.enqueue(session, procedure_id, "fake_input").id
        earlier = session.exec(select(Job).where(Job.procedure_id == procedure_id, Job.stage == "fake_reader")).one()
        earlier.status = "done"
    runner.execute_job(second)  # none queued: it asks for one
    with session_scope(write=False) as session:
        assert _stages(session, procedure_id) == ["fake_input", "fake_reader", "fake_input", "fake_reader"]
