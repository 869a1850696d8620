"""`lesionmap demo --no-serve` on a tiny procedure: every layer lands in the database, login works."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_demo_prepares_every_layer(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("LESIONMAP_")}
    env["LESIONMAP_DATA_DIR"] = str(tmp_path)
    args = [sys.executable, "-m", "app.cli", "demo", "--frames", "200", "--size", "160x144", "--lesions", "2",
            "--no-serve"]
    first = subprocess.run(args, env=env, capture_output=True, text=True, timeout=1200)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "demo login: demo@lesionmap.local" in first.stdout
    check = subprocess.run([sys.executable, "-c", (
        "from sqlmodel import select\n"
        "from app.core.db import session_scope\n"
        "from app.models import Job\n"
        "with session_scope(write=False) as s:\n"
        "    print(sorted((j.stage, j.status.value) for j in s.exec(select(Job)).all()))\n")],
        env=env, capture_output=True, text=True, timeout=120)
    jobs = eval(check.stdout)  # noqa: S307 - our own repr of a list of tuples
    assert {stage for stage, status in jobs if status == "done"} >= {
        "ingest", "topology", "tracking", "local3d", "identity"}
    again = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "reusing the synthetic procedure" in again.stdout
    assert "already analysed" in again.stdout
