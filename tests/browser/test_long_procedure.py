"""The pages stay responsive on a 45,000-frame procedure with 32 tracks: measures the timeline's draw
time, the server's frame-fetch p50/p95, and the viewer's cold frame show, step (F) and playback in real
Chromium, and prints them (no timing asserts; the figures go to test-artifacts/perf-45k.json). The
procedure is seeded into the server's database by tests/browser/long_procedure.py (a real 45k-frame
video at 128x96, synthetic Layer 1 rows and a 45k-entry assignments document). The same viewer figures
are then taken on a clinical-size video, with the browser's decoder and with server JPEGs
(?decoder=server), then with the frame pack Layer 1 leaves: LESIONMAP_PERF_SIZE (default 1240x1080),
LESIONMAP_PERF_FRAMES (default 500; 45000 for a full-length one, which takes several minutes to
encode) and LESIONMAP_PERF_GOP (default 50, a keyframe every 2 s like clinical encodes)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

from tests.browser.conftest import REPO, log_in, screenshot
from tests.browser.long_procedure import FRAMES, TRACKS, write_long_video

pytestmark = pytest.mark.browser
BIG_SIZE = tuple(int(v) for v in os.environ.get("LESIONMAP_PERF_SIZE", "1240x1080").split("x"))
BIG_FRAMES = int(os.environ.get("LESIONMAP_PERF_FRAMES", "500"))
BIG = f"{BIG_SIZE[0]}x{BIG_SIZE[1]}"
BIG_GOP = int(os.environ.get("LESIONMAP_PERF_GOP", "50"))  # frames per keyframe: what a cold seek decodes

MEASURE_FETCH = """async (indices) => {
  const times = [];
  for (const r of indices) {
    const t = performance.now();
    const res = await fetch(`/api/procedures/${document.getElementById('procedure').dataset.id}/frames/${r}.jpg`);
    if (!res.ok) throw new Error(`frame ${r}: ${res.status}`);
    await res.blob();
    times.push(performance.now() - t);
  }
  return times;
}"""

# The viewer's own path: from asking for a registry index to that frame on screen (a <video> frame
# handed to the compositor, or a JPEG loaded, whichever comes first). Each jump starts from an idle
# player, as a person's click does: the video's seek has finished, and 100 ms have passed.
MEASURE_SHOW = """async (indices) => {
  const p = window.lesionmapViewer.player, times = [], sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  p.pause();
  for (const r of indices) {
    const t = performance.now();
    p.show(r);
    await p.whenShown(r);
    times.push(performance.now() - t);
    for (let k = 0; k < 100 && p.mode === 'video' && (p.seeking || p.shownFrame !== p.frame); k++) await sleep(20);
    await sleep(100);
  }
  return times;
}"""

MEASURE_REDRAW = """(n) => {
  const t = window.lesionmapViewer.timeline, times = [];
  for (let i = 0; i < n; i++) { const s = performance.now(); t.draw(); times.push(performance.now() - s); }
  return times;
}"""


def _pct(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def _shown(page) -> int:
    return int(page.get_attribute("#frame-wrap", "data-index"))


def _viewer_figures(page, cold: list[int], step_from: int) -> dict:
    """Cold show of `cold`, 30 F steps and 3 s of playback through the viewer of the page open now."""
    page.wait_for_function("() => document.getElementById('frame-wrap').dataset.video !== 'opening'", timeout=30_000)
    show = page.evaluate(MEASURE_SHOW, cold)
    page.evaluate(f"window.lesionmapViewer.player.show({step_from})")
    page.wait_for_function(f"() => document.getElementById('frame-wrap').dataset.index === '{step_from}'")
    page.locator("#boxes").click(position={"x": 3, "y": 3})  # keys reach the viewer, not the number field
    steps = []
    for k in range(1, 31):  # time from the key press to the next frame on screen
        start = page.evaluate("performance.now()")
        page.keyboard.press("f")
        page.wait_for_function(f"() => document.getElementById('frame-wrap').dataset.index === '{step_from + k}'")
        steps.append(page.evaluate("performance.now()") - start)
    before = _shown(page)
    page.keyboard.press(" ")
    page.wait_for_timeout(3000)
    page.keyboard.press(" ")
    log = page.evaluate("window.lesionmapViewer.player.playLog")
    frames_seen = [f for _, f in log]
    steady = (len(log) - 1) / ((log[-1][0] - log[0][0]) / 1000) if len(log) > 1 else 0.0
    jpeg_first = page.evaluate("window.lesionmapViewer.player.jpegFirst")
    return {"mode": page.get_attribute("#frame-wrap", "data-mode"), "server_jpeg_came_first": jpeg_first,
            "video_problem": page.evaluate("window.lesionmapViewer.player.videoProblem || null"),
            "show_cold_ms_p50": round(_pct(show, 0.5), 1), "show_cold_ms_p95": round(_pct(show, 0.95), 1),
            "step_f_ms_p50": round(_pct(steps, 0.5), 1), "step_f_ms_p95": round(_pct(steps, 0.95), 1),
            # frames on screen per second, first to last shown frame; and the old figure: frames advanced in 3 s
            "playback_fps": round(steady, 1), "playback_fps_3s_window": round((_shown(page) - before) / 3.0, 1),
            "playback_frames_skipped": sum(max(0, b - a - 1) for a, b in zip(frames_seen, frames_seen[1:], strict=False))}


def test_45k_frames_and_32_tracks_stay_responsive(page, server, tmp_path):
    video = write_long_video(tmp_path / "long45k.mp4")
    seeded = subprocess.run([sys.executable, "-m", "tests.browser.long_procedure", str(video)], env=server.env,
                            cwd=REPO, capture_output=True, text=True, timeout=300)
    assert seeded.returncode == 0, seeded.stderr
    pid = int(seeded.stdout.strip().splitlines()[-1])
    log_in(page, server)

    page.goto(f"{server.url}/procedures/{pid}")
    page.wait_for_function(f"() => document.getElementById('timeline').dataset.points === '{FRAMES}'", timeout=60_000)
    ready_ms = page.evaluate("performance.now()")
    resources = page.evaluate("""() => Object.fromEntries(performance.getEntriesByType('resource')
        .filter((e) => /topology\\/(assignments|nodes|growth|revisits)|\\/tracks$/.test(e.name))
        .map((e) => [e.name.replace(/^.*\\/api\\/procedures\\/\\d+\\//, '').split('?')[0], Math.round(e.duration)]))""")
    first_draw = float(page.get_attribute("#timeline", "data-draw-ms"))
    page.wait_for_function(f"() => document.querySelectorAll('#lanes .lane').length === {TRACKS}", timeout=60_000)
    redraws = page.evaluate(MEASURE_REDRAW, 20)

    rng = __import__("random").Random(0)
    cold = rng.sample(range(FRAMES), 60)
    fetch_cold = page.evaluate(MEASURE_FETCH, cold)
    fetch_warm = page.evaluate(MEASURE_FETCH, cold[:30])

    small = _viewer_figures(page, rng.sample(range(FRAMES), 40), 30000)

    # A click on the timeline jumps there and shows the matched node's key frame beside the frame.
    page.locator("#timeline-overlay").scroll_into_view_if_needed()
    box = page.locator("#timeline-overlay").bounding_box()
    page.mouse.click(box["x"] + 44 + (box["width"] - 56) * 0.25, box["y"] + box["height"] / 2)
    page.wait_for_function("() => !document.getElementById('node-frame').hidden && document.getElementById('node-frame').complete"
                           " && document.getElementById('node-frame').naturalWidth > 0")
    assert "→ node" in page.inner_text("#node-caption")
    assert abs(int(page.input_value("#goto")) - FRAMES // 4) < 200
    screenshot(page, "08-viewer-45k")

    # The same at a clinical size (a keyframe every 50 frames): the browser's decoder, then server JPEGs.
    big = write_long_video(tmp_path / "big.mp4", frames=BIG_FRAMES, size=BIG_SIZE, gop=BIG_GOP)
    registered = subprocess.run([sys.executable, "-m", "tests.browser.long_procedure", str(big), str(BIG_FRAMES), BIG],
                                env=server.env, cwd=REPO, capture_output=True, text=True, timeout=3600)
    assert registered.returncode == 0, registered.stderr
    big_id = int(registered.stdout.strip().splitlines()[-1])
    page.goto(f"{server.url}/procedures/{big_id}")
    page.wait_for_function("() => ['shown', 'dropped'].includes(document.getElementById('frame-wrap').dataset.video)")
    # Every measure asks for frames no earlier one did (the video's seeks race server JPEGs, which the
    # server keeps): steps and playback start at 10 with JPEGs and at N/2 with the video (30 steps, then
    # up to 3 s of frames), cold jumps go to random frames outside both.
    jpeg_run, video_run = range(0, 10 + 31 + 80), range(BIG_FRAMES // 2, BIG_FRAMES // 2 + 31 + 80)
    free = [f for f in range(BIG_FRAMES) if f not in jpeg_run and f not in video_run]
    order = rng.sample(free, 110)
    fetch_big = page.evaluate(MEASURE_FETCH, order[:30])
    big_video = _viewer_figures(page, order[30:70], video_run[0])
    page.goto(f"{server.url}/procedures/{big_id}?decoder=server")
    page.wait_for_function(f"() => document.getElementById('frame').naturalWidth === {BIG_SIZE[0]}")
    big_jpeg = _viewer_figures(page, order[70:], jpeg_run[0] + 10)
    # The same video once Layer 1 has run: its decode left the frame pack, so every server JPEG is a read.
    packed = subprocess.run([sys.executable, "-m", "tests.browser.long_procedure", str(big), str(BIG_FRAMES), BIG,
                             "pack"], env=server.env, cwd=REPO, capture_output=True, text=True, timeout=3600)
    assert packed.returncode == 0, packed.stderr
    page.goto(f"{server.url}/procedures/{int(packed.stdout.strip().splitlines()[-1])}")
    page.wait_for_function("() => ['shown', 'dropped'].includes(document.getElementById('frame-wrap').dataset.video)")
    packed_order = rng.sample(free, 70)
    fetch_packed = page.evaluate(MEASURE_FETCH, packed_order[:30])
    big_packed = _viewer_figures(page, packed_order[30:], video_run[0])

    figures = {
        "frames": FRAMES, "tracks": TRACKS, "page_ready_ms": round(ready_ms, 1),
        "timeline_first_draw_ms": round(first_draw, 2), "api_fetch_ms": resources,
        "timeline_redraw_ms_median": round(_pct(redraws, 0.5), 2), "timeline_redraw_ms_max": round(max(redraws), 2),
        "frame_fetch_cold_ms_p50": round(_pct(fetch_cold, 0.5), 1), "frame_fetch_cold_ms_p95": round(_pct(fetch_cold, 0.95), 1),
        "frame_fetch_cached_ms_p95": round(_pct(fetch_warm, 0.95), 1),
        f"frame_fetch_{BIG}_cold_ms_p50": round(_pct(fetch_big, 0.5), 1),
        f"frame_fetch_{BIG}_cold_ms_p95": round(_pct(fetch_big, 0.95), 1),
        **{f"viewer_{k}": v for k, v in small.items()},
        **{f"viewer_{BIG}_{k}": v for k, v in big_video.items()},
        **{f"viewer_{BIG}_server_jpeg_{k}": v for k, v in big_jpeg.items()},
        f"frame_fetch_{BIG}_packed_cold_ms_p50": round(_pct(fetch_packed, 0.5), 1),
        f"frame_fetch_{BIG}_packed_cold_ms_p95": round(_pct(fetch_packed, 0.95), 1),
        **{f"viewer_{BIG}_packed_{k}": v for k, v in big_packed.items()},
        "big_frames": BIG_FRAMES, "big_gop": BIG_GOP, "load_average": [round(x, 2) for x in os.getloadavg()],
        "machine": f"{platform.machine()} {platform.processor() or ''} cpus={__import__('os').cpu_count()}".strip(),
    }
    out = REPO / "test-artifacts" / "perf-45k.json"
    out.write_text(json.dumps(figures, indent=2))
    print("\n45k-frame UI figures (" + figures["machine"] + ")")
    for k, v in figures.items():
        print(f"  {k:44s} {v}")
    assert len(fetch_cold) == 60 and not page.errors, page.errors
    assert small["mode"] == "video" and big_video["mode"] == "video" and big_jpeg["mode"] == "jpeg"
    assert big_packed["mode"] == "video"
