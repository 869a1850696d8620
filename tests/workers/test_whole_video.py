"""A worker running several jobs at once runs one whole-video stage (Layer 1) at a time beside the
others: two at once would double its peak memory. The second goes back to the queue, still queued,
and runs once the first is done; in immediate mode it waits its turn."""

from __future__ import annotations

import threading
import time

import pytest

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


def _status(job_id):
    with session_scope(write=False) as session:
        return session.get(Job, job_id).status


def test_a_second_whole_video_job_goes_back_to_the_queue_and_others_run_beside_the_first(stages, monkeypatch):
    ids, spans, inside = stages
    later = []
    monkeypatch.setattr(runner, "_waits_for_turn", lambda: False)  # a real queue delivers it again
    monkeypatch.setattr(runner, "dispatch_later", lambda job_id, delay_s: later.append((job_id, delay_s)))
    first = threading.Thread(target=runner.execute_job, args=(ids[0],))
    first.start()
    assert inside.wait(10)
    runner.execute_job(ids[1])  # returns at once: this process's turn is taken
    assert later == [(ids[1], runner.WHOLE_VIDEO_RETRY_S)] and _status(ids[1]) == "queued"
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
