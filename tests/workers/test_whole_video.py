"""A worker running several jobs at once runs one whole-video stage (Layer 1) at a time beside the
others: two at once would double its peak memory. The one waiting stays queued."""

from __future__ import annotations

import threading
import time

from app.core.db import session_scope
from app.models import Job
from app.workers import runner


def test_whole_video_jobs_take_turns_and_others_run_beside_them(procedure_id, fake_stage, monkeypatch):
    monkeypatch.setattr(runner, "dispatch", lambda job_id: None)  # the test plays the job threads
    spans: dict[str, list[tuple[float, float]]] = {"whole": [], "other": []}
    inside = threading.Event()
    waiting_status = []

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
    first = threading.Thread(target=runner.execute_job, args=(ids[0],))
    first.start()
    assert inside.wait(10)
    rest = [threading.Thread(target=runner.execute_job, args=(job_id,)) for job_id in ids[1:]]
    for thread in rest:
        thread.start()
    time.sleep(0.2)
    with session_scope(write=False) as session:
        waiting_status.append(session.get(Job, ids[1]).status)
    for thread in (first, *rest):
        thread.join(30)
    (a0, a1), (b0, b1) = sorted(spans["whole"])
    assert b0 >= a1, "two whole-video jobs ran at once"
    (c0, c1), = spans["other"]
    assert c0 < a1, "the other job waited for the whole-video one"
    assert waiting_status == ["queued"]
    with session_scope(write=False) as session:
        assert [session.get(Job, i).status for i in ids] == ["done"] * 3
