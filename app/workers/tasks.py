"""Huey tasks. They take ids only; the Job row carries everything else."""

from __future__ import annotations

from app.workers.queue import huey
from app.workers.runner import execute_job


@huey.task()
def run_job(job_id: int) -> None:
    execute_job(job_id)
