"""Correcting a track in a real browser over a real server and worker: the physician scrubs to a
frame of the track, drags its box, sees the box at once and the keyframe's mark on the lane when the
correction is applied, clicks the mark to come back to its frame, and undoes it with U."""

from __future__ import annotations

import pytest

from tests.browser.conftest import SCREENSHOTS, log_in, upload_and_track
from tests.utils.videos import write_blob_video

pytestmark = pytest.mark.browser

FRAME = 20


def test_dragging_a_track_box_makes_a_keyframe_that_undo_removes(page, server, tmp_path):
    log_in(page, server)
    video = write_blob_video(tmp_path / "correct.mp4", frames=30)
    pid, _ = upload_and_track(page, server, video)
    track = page.request.get(f"{server.url}/api/procedures/{pid}/tracks").json()[0]["id"]

    page.goto(f"{server.url}/procedures/{pid}")
    page.locator(f".lane[data-track='{track}'] .lane-key-prompt").wait_for()
    assert page.locator(".lane-key-physician").count() == 0
    page.locator("#scrub").focus()
    for _ in range(FRAME):  # scrub forward to a frame the tracker propagated to
        page.keyboard.press("f")
    page.wait_for_function(f"() => window.lesionmapViewer.player.videoFrame === {FRAME}")
    box = page.locator(f"rect.track-box[data-track='{track}']")
    box.wait_for()
    before = page.evaluate(f"() => window.lesionmapViewer.boxes.trackBoxes.find((b) => b.id === {track}).box")

    at = box.bounding_box()
    cx, cy = at["x"] + at["width"] / 2, at["y"] + at["height"] / 2
    scale = at["width"] / (before[2] - before[0])  # screen pixels per source pixel
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 10 * scale, cy + 6 * scale, steps=5)
    page.mouse.up()
    shown = page.evaluate(f"() => window.lesionmapViewer.boxes.trackBoxes.find((b) => b.id === {track}).box")
    assert shown[0] == pytest.approx(before[0] + 10, abs=1) and shown[1] == pytest.approx(before[1] + 6, abs=1), (before, shown)  # at once, before the job ends
    mark = page.locator(f".lane[data-track='{track}'] .lane-key-physician[data-frame='{FRAME}']")
    mark.wait_for()
    page.wait_for_function("() => document.querySelector('#viewer-status').textContent.includes('done')", timeout=60_000)
    keyframes = page.request.get(f"{server.url}/api/tracks/{track}/keyframes").json()
    assert [(k["frame"], k["kind"]) for k in keyframes if k["kind"] == "drawn"] == [(FRAME, "drawn")]
    assert abs(keyframes[-1]["x0"] - shown[0]) < 0.2
    mark.wait_for()  # still there after the lane was reloaded from the server
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.locator("#lanes").screenshot(path=str(SCREENSHOTS / "lane_keyframe.png"))

    page.keyboard.press("Shift+D")
    page.wait_for_function(f"() => window.lesionmapViewer.player.videoFrame === {FRAME - 10}")
    mark.click()  # the mark jumps to its frame
    page.wait_for_function(f"() => window.lesionmapViewer.player.videoFrame === {FRAME}")

    page.locator("body").click(position={"x": 5, "y": 5})
    page.keyboard.press("u")
    page.wait_for_function("() => document.querySelector('#viewer-status').textContent.includes('Undoing')")
    page.wait_for_function("() => /Undoing.*done/.test(document.querySelector('#viewer-status').textContent)",
                           timeout=60_000)
    assert page.locator(".lane-key-physician").count() == 0
    assert not [k for k in page.request.get(f"{server.url}/api/tracks/{track}/keyframes").json() if k["kind"] == "drawn"]
    back = page.evaluate(f"() => window.lesionmapViewer.boxes.trackBoxes.find((b) => b.id === {track}).box")
    assert back == pytest.approx(before, abs=0.5)
    assert not page.errors, page.errors
