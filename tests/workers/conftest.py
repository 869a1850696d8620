"""Fixtures for the job machinery tests: a procedure row to hang jobs on, and fake stages."""

from __future__ import annotations

import pytest
from sqlmodel import select

from app.core.db import session_scope
from app.models import Job, JobStatus, Procedure, User
from app.stages import STAGES, Stage
from tests.utils.users import new_user


@pytest.fixture(autouse=True)
def _no_leftover_running_jobs():
    """Other tests share the database: leave no running row behind for /health or a sweep to find."""
    yield
    with session_scope() as session:
        for job in session.exec(select(Job).where(Job.status == JobStatus.running)).all():
            job.status = JobStatus.failed


@pytest.fixture
def procedure_id():
    email = new_user()
    with session_scope() as session:
        user = session.exec(select(User).where(User.email == email)).one()
        procedure = Procedure(name="p", owner_id=user.id, video_file="videos/none.mp4", sha256="0" * 64,
                              size_bytes=1, fps=25, frame_count=1, width=1, height=1)
        session.add(procedure)
        session.flush()
        return procedure.id


@pytest.fixture
def fake_stage():
    added = []

    def add(name, run, then=None, on_failure=None, **fields):
        STAGES[name] = Stage(name, run, then, on_failure, **fields)
        added.append(name)

    yield add
    for name in added:
        STAGES.pop(name, None)
