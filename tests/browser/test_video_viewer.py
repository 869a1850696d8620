"""The viewer plays and steps the procedure's video with the browser's own decoder (range requests on
GET /api/procedures/{id}/video), and the frame it reports is the frame on screen: each test frame carries
its index as a white column at x = 3 * index mod 300, read back from the <video> element through a canvas.
A file the browser cannot play (MPEG-4 Part 2 in AVI) falls back to server-decoded JPEG frames."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import av
import numpy as np
import pytest

from tests.browser.conftest import REPO, log_in

pytestmark = pytest.mark.browser
W, H, FRAMES = 300, 160, 400

# The column of the white bar in the frame on screen: the <video> element's, or the server's JPEG shown
# over it while the video's seek has not finished (or the video element's, with which = 'video').
READ_BAR = """(which) => {
  const img = document.getElementById('frame'), video = document.getElementById('video');
  const v = which === 'video' || img.hidden ? video : img, c = document.createElement('canvas');
  c.width = v.videoWidth || v.naturalWidth; c.height = v.videoHeight || v.naturalHeight;
  const g = c.getContext('2d'); g.drawImage(v, 0, 0);
  const row = g.getImageData(0, Math.floor(c.height / 2), c.width, 1).data;
  let best = -1, value = -1;
  for (let x = 0; x < c.width; x++) { const s = row[4 * x] + row[4 * x + 1] + row[4 * x + 2]; if (s > value) { value = s; best = x; } }
  return best;
}"""


def _write(path, container_format=None, codec="libx264"):
    with av.open(str(path), "w", format=container_format) as out:
        stream = out.add_stream(codec, rate=25)
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        if codec == "libx264":
            stream.options = {"preset": "ultrafast", "g": "50"}
        rgb = np.zeros((H, W, 3), np.uint8)
        for i in range(FRAMES):
            rgb[:] = 40
            rgb[:, (3 * i) % W: (3 * i) % W + 2] = 255
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def _register(server, video) -> int:
    done = subprocess.run([sys.executable, "-m", "tests.browser.long_procedure", str(video), str(FRAMES), f"{W}x{H}"],
                          env=server.env, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return int(done.stdout.strip().splitlines()[-1])


def _frame(page) -> int:
    return int(page.get_attribute("#frame-wrap", "data-frame"))


def _bar_matches(page) -> None:
    frame = _frame(page)
    assert abs(page.evaluate(READ_BAR, "shown") - (3 * frame) % W) <= 1, f"frame {frame} reported, another one on screen"
    # The video catches up with a JPEG that came first, and then shows the same frame.
    page.wait_for_function(f"() => window.lesionmapViewer.player.shownFrame === {frame}"
                           " && document.getElementById('frame').hidden")
    assert abs(page.evaluate(READ_BAR, "video") - (3 * frame) % W) <= 1, f"the video is not on frame {frame}"


def test_viewer_plays_and_steps_the_video_element(page, server, tmp_path):
    pid = _register(server, _write(tmp_path / "bars.mp4"))
    log_in(page, server)
    page.goto(f"{server.url}/procedures/{pid}")
    page.wait_for_function("() => document.getElementById('frame-wrap').dataset.mode === 'video'", timeout=30_000)
    assert page.is_hidden("#frame") and page.is_visible("#video")
    _bar_matches(page)

    page.locator("#goto").fill("137")
    page.locator("#goto").press("Enter")
    page.wait_for_function("() => document.getElementById('frame-wrap').dataset.index === '137'")
    _bar_matches(page)
    page.locator("#boxes").click(position={"x": 3, "y": 3})
    for k in range(1, 6):  # F steps one frame forward, D one back, each to exactly that frame
        page.keyboard.press("f")
        page.wait_for_function(f"() => document.getElementById('frame-wrap').dataset.index === '{137 + k}'")
        _bar_matches(page)
    page.keyboard.press("d")
    page.wait_for_function("() => document.getElementById('frame-wrap').dataset.index === '141'")
    _bar_matches(page)
    assert page.input_value("#goto") == "141"

    page.keyboard.press(" ")
    page.wait_for_timeout(1500)
    page.keyboard.press(" ")
    page.wait_for_timeout(300)
    played = page.evaluate("window.lesionmapViewer.player.playLog.map((e) => e[1])")
    assert len(played) > 5 and played == sorted(played) and played[0] > 141, played[:10]
    _bar_matches(page)  # paused on the frame the player reports
    assert page.input_value("#goto") == str(_frame(page))
    requests = page.evaluate("performance.getEntriesByType('resource').map((e) => e.name)")
    assert any(r.endswith(f"/api/procedures/{pid}/video") for r in requests)
    # Opening the viewer is an opening of the video in the audit trail; its seeks are not more of them.
    with sqlite3.connect(server.data_dir / "lesionmap.db") as db:
        openings = db.execute("SELECT count(*) FROM audit_event WHERE action = 'read_video' AND target_id = ?",
                              (pid,)).fetchone()[0]
    assert openings == 1, openings
    assert not page.errors, page.errors


def test_a_video_the_browser_cannot_play_falls_back_to_jpeg_frames(page, server, tmp_path):
    pid = _register(server, _write(tmp_path / "bars.avi", container_format="avi", codec="mpeg4"))
    log_in(page, server)
    page.goto(f"{server.url}/procedures/{pid}")
    page.wait_for_function("() => document.getElementById('frame-wrap').dataset.video === 'dropped'", timeout=30_000)
    assert "decoded by the server" in page.inner_text("#viewer-status")
    assert page.get_attribute("#frame-wrap", "data-mode") == "jpeg"
    page.locator("#boxes").click(position={"x": 3, "y": 3})
    page.keyboard.press("f")
    page.wait_for_function("() => document.getElementById('frame').dataset.index === '1'")
    assert page.is_visible("#frame") and page.evaluate("document.getElementById('frame').naturalWidth") == W
    assert not page.errors, page.errors
