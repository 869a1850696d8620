"""What users see of a failed job: one line, no traceback, no server paths; the log keeps the rest."""

from __future__ import annotations

import logging
import traceback

import pytest

from app.core.db import session_scope
from app.models import Job
from app.workers import runner


def _enqueue(procedure_id, stage) -> int:
    with session_scope() as session:
        return runner.enqueue(session, procedure_id, stage).id


def test_stage_error_is_one_line_without_paths_and_the_traceback_is_logged(client, procedure_id, fake_stage,
                                                                          caplog):
    def run(ctx):
        open("/srv/lesionmap/data/artifacts/7/secret/missing.npz")  # noqa: SIM115 - raises at once

    fake_stage("fake_path_error", run)
    with caplog.at_level(logging.ERROR, logger="lesionmap.worker"):
        job_id = _enqueue(procedure_id, "fake_path_error")
    shown = client.get(f"/api/jobs/{job_id}").json()
    assert shown["status"] == "failed"
    assert shown["error"] == "FileNotFoundError: [Errno 2] No such file or directory: 'missing.npz'"
    listed = client.get(f"/api/procedures/{procedure_id}/jobs").json()["data"]
    assert [j["error"] for j in listed] == [shown["error"]]
    logged = [(r.getMessage(), "".join(traceback.format_exception(*r.exc_info))) for r in caplog.records if r.exc_info]
    assert any(f"job {job_id}" in message and "Traceback" in trace and "/srv/lesionmap/data/artifacts/7/secret"
               in trace for message, trace in logged)


def test_retried_error_keeps_one_line_too(procedure_id, fake_stage):
    def run(ctx):
        raise RuntimeError("first line\n  File \"/opt/app/x.py\", line 3, in run\nsecond line")

    fake_stage("fake_multiline", run)
    job_id = _enqueue(procedure_id, "fake_multiline")
    with session_scope(write=False) as session:
        job = session.get(Job, job_id)
    assert job.status == "failed" and job.attempts == 2
    assert job.error == "RuntimeError: first line"


@pytest.mark.parametrize(("exc", "shown"), [
    (RuntimeError("boom"), "RuntimeError: boom"),
    (ValueError(""), "ValueError"),
    (OSError("cannot open /home/ana/case 3/video.mp4"), "OSError: cannot open case 3/video.mp4"),
    (RuntimeError("OpenCV(4.10.0) /io/opencv/modules/imgproc/src/resize.cpp:4152: error: (-215) !ssize.empty()\n"),
     "RuntimeError: OpenCV(4.10.0) resize.cpp:4152: error: (-215) !ssize.empty()"),
    (OSError(r"C:\Users\ana\data\video.mp4 is locked"), "OSError: video.mp4 is locked"),
    (ValueError("ratio 3/4 of videos/a.mp4 at redis://127.0.0.1:6379/0"),
     "ValueError: ratio 3/4 of videos/a.mp4 at redis://127.0.0.1:6379/0"),
    (RuntimeError("x" * 1000), "RuntimeError: " + "x" * (runner.ERROR_MAX_CHARS - len("RuntimeError: "))),
])
def test_public_error(exc, shown):
    assert runner.public_error(exc) == shown
