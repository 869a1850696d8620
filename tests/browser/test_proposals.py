"""A sighting proposal in a real browser over a real server and worker: the blob boxed once at frame
6 is proposed where it shows again (frames 22-35); the physician selects it, accepts it with its key
(A), and the new track appears beside the first."""

from __future__ import annotations

import pytest

from tests.browser.conftest import SCREENSHOTS, log_in, upload_and_track, wait_idle
from tests.utils.videos import write_blob_video

pytestmark = pytest.mark.browser


def test_accepting_a_proposal_with_its_key_makes_a_track(page, server, tmp_path):
    log_in(page, server)
    video = write_blob_video(tmp_path / "twice.mp4", frames=36, hidden=range(14, 22))
    pid, jobs = upload_and_track(page, server, video)
    assert any(j["stage"] == "proposals" and j["status"] == "done" for j in jobs), jobs

    page.goto(f"{server.url}/procedures/{pid}")
    card = page.locator(".proposal").first
    card.wait_for()
    frame = page.evaluate("() => window.lesionmapViewer.proposals.current().frame")
    assert 22 <= frame <= 35
    assert page.locator(".proposal-track img").count() >= 1  # beside the track's representative view
    page.locator("#proposal-list img").first.wait_for()
    page.locator("body").click(position={"x": 5, "y": 5})
    page.keyboard.press("j")
    page.wait_for_function(f"() => window.lesionmapViewer.player.videoFrame === {frame}")
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.locator("#proposal-list").screenshot(path=str(SCREENSHOTS / "proposal_queue.png"))
    page.keyboard.press("a")
    page.wait_for_function("() => document.querySelector('#proposals-status').textContent.includes('Accepted')")
    wait_idle(page, server, pid)
    page.wait_for_function("() => window.lesionmapViewer.tracks.tracks.length === 2", timeout=60_000)
    rows = page.locator("#track-list tbody tr")
    assert rows.count() == 2
    prompts = page.request.get(f"{server.url}/api/procedures/{pid}/prompts").json()
    made = [p for p in prompts if p["source"] == "proposal"]
    assert len(made) == 1 and made[0]["frame"] == frame and made[0]["track_id"] is not None
    assert "proposal" in page.inner_text("#prompt-list")
    assert not page.errors, page.errors
