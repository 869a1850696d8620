"""A track that bridged frames without seeing its lesion shows them as lost on its lane, in a real
browser over a real server and worker (the default tracker, NanoTrack)."""

from __future__ import annotations

import pytest

from tests.browser.conftest import SCREENSHOTS, log_in, upload_and_track
from tests.utils.videos import write_blob_video

pytestmark = pytest.mark.browser


def test_the_lane_marks_the_frames_where_the_lesion_was_lost(page, server, tmp_path):
    log_in(page, server)
    # the disc is out of view for three frames: the track bridges them and goes on once it is back
    video = write_blob_video(tmp_path / "gap.mp4", frames=36, hidden=range(14, 17))
    pid, jobs = upload_and_track(page, server, video)
    assert all(j["status"] == "done" for j in jobs), jobs

    page.goto(f"{server.url}/procedures/{pid}")
    lost = page.locator(".lane .lane-lost")
    lost.first.wait_for()
    assert lost.count() == 1
    assert "frames 14–16" in lost.first.get_attribute("title")
    assert "some lost" in page.inner_text("#track-list")
    record = page.request.get(f"{server.url}/api/procedures/{pid}/record").json()
    assert record["lesions"][0]["tracks"][0]["lost_intervals"] == [[14, 16]]
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.locator("#lanes").screenshot(path=str(SCREENSHOTS / "lane_lost_frames.png"))
    assert not page.errors, page.errors
