"""A stage that kills its worker every time it runs (as the OOM killer would on a video too large for
the host), for real: `serve` restarts its worker after each death, the job is re-queued after a
back-off until its death allowance is spent, and the procedure page shows why it failed."""

from __future__ import annotations

import time

import pytest

from app.workers import faults
from tests.browser.conftest import log_in, running_server, screenshot
from tests.utils.videos import write_blob_video

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # Layer 1 dies each time its work is done, before it is recorded; two deaths are allowed.
    with running_server(tmp_path_factory.mktemp("server"), LESIONMAP_JOB_MAX_DEATHS="2",
                        LESIONMAP_JOB_DEATH_BACKOFF_S="0.2",
                        **{faults.KILL_AT_ENV: f"{faults.BEFORE_OUTCOME}:topology"}) as running:
        yield running


def test_a_stage_that_keeps_killing_its_worker_fails_and_the_page_says_why(page, server, tmp_path):
    log_in(page, server)
    headers = {"X-CSRF-Token": page.get_attribute('meta[name="csrf-token"]', "content")}
    video = write_blob_video(tmp_path / "twice.mp4", frames=36, hidden=range(14, 22))
    pid = page.request.post(f"{server.url}/api/procedures?filename=twice.mp4", headers=headers,
                            data=video.read_bytes()).json()["procedure"]["id"]
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        jobs = {j["stage"]: j for j in page.request.get(f"{server.url}/api/procedures/{pid}/jobs").json()["data"]}
        if jobs.get("topology", {}).get("status") in ("done", "failed"):
            break
        time.sleep(0.5)
    topology = jobs["topology"]
    assert topology["status"] == "failed", (topology, server.log.read_text()[-3000:])
    assert topology["deaths"] == 2 and topology["attempts"] == 2
    assert topology["error"].startswith("the worker process died 2 times while running this job; last seen ")
    assert topology["error"].endswith(" — possibly out of memory; retry to run it again")
    assert jobs["ingest"]["status"] == "done"
    assert server.log.read_text().count("exited with status -9; starting it again") == 2

    page.goto(f"{server.url}/procedures/{pid}")
    badge = page.locator("#jobs .job[data-stage='topology']")
    badge.wait_for()
    assert badge.get_attribute("data-status") == "failed"
    assert badge.locator(".error").inner_text() == topology["error"]
    assert badge.get_by_role("button", name="Retry").is_visible()
    screenshot(page, "worker-deaths-01-failed")
