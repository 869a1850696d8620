"""Named points in a job's recovery path where a test kills this worker process with SIGKILL, as the
kernel's OOM killer or `kill -9` would: the only way to show that a death at exactly that point is
recovered from.

Read from the environment at each point, not from Settings: it is no configuration of lesionmap, and
nothing but a test sets it (a subprocess's environment)."""

from __future__ import annotations

import os
import signal

# "point" kills every job there; "point:stage" only the jobs of that stage.
KILL_AT_ENV = "LESIONMAP_TEST_KILL_AT"
# After the stage's work is done and before its outcome is written to the job row.
BEFORE_OUTCOME = "before-outcome"
# After the job is marked done and before its follow-up jobs are created.
AFTER_DONE = "after-done"
# After the follow-up jobs are created and before they are handed to the queue.
AFTER_FOLLOWUPS_CREATED = "after-followups-created"


def kill_point(name: str, stage: str) -> None:
    if os.environ.get(KILL_AT_ENV) in (name, f"{name}:{stage}"):
        os.kill(os.getpid(), signal.SIGKILL)
