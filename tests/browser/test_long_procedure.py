"""The pages stay responsive on a 45,000-frame procedure with 32 tracks: measures the timeline's draw
time and the frame-fetch p50/p95 in real Chromium and prints them (no timing asserts; the figures go
to the report). The procedure is seeded into the server's database by tests/browser/long_procedure.py
(a real 45k-frame video at 128x96, synthetic Layer 1 rows and a 45k-entry assignments document)."""

from __future__ import annotations

import json
import platform
import subprocess
import sys

import pytest

from tests.browser.conftest import REPO, log_in, screenshot
from tests.browser.long_procedure import FRAMES, TRACKS, write_long_video

pytestmark = pytest.mark.browser
BIG_FRAMES = 500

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

MEASURE_REDRAW = """(n) => {
  const t = window.lesionmapViewer.timeline, times = [];
  for (let i = 0; i < n; i++) { const s = performance.now(); t.draw(); times.push(performance.now() - s); }
  return times;
}"""


def _pct(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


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

    # Stepping with F through the viewer: time from key press to the new frame shown.
    page.locator("#goto").fill("30000")
    page.locator("#goto").press("Enter")
    page.wait_for_function("() => document.getElementById('frame').dataset.index === '30000'")
    page.locator("#boxes").click(position={"x": 3, "y": 3})
    steps = []
    for k in range(1, 31):
        start = page.evaluate("performance.now()")
        page.keyboard.press("f")
        page.wait_for_function(f"() => document.getElementById('frame').dataset.index === '{30000 + k}'")
        steps.append(page.evaluate("performance.now()") - start)
    # Playback (Space): frames shown per second while the server decodes them.
    page.keyboard.press(" ")
    page.wait_for_timeout(3000)
    page.keyboard.press(" ")
    played = int(page.get_attribute("#frame", "data-index")) - (30000 + len(steps))

    # A click on the timeline jumps there and shows the matched node's key frame beside the frame.
    page.locator("#timeline-overlay").scroll_into_view_if_needed()
    box = page.locator("#timeline-overlay").bounding_box()
    page.mouse.click(box["x"] + 44 + (box["width"] - 56) * 0.25, box["y"] + box["height"] / 2)
    page.wait_for_function("() => !document.getElementById('node-frame').hidden && document.getElementById('node-frame').complete"
                           " && document.getElementById('node-frame').naturalWidth > 0")
    assert "→ node" in page.inner_text("#node-caption")
    assert abs(int(page.input_value("#goto")) - FRAMES // 4) < 200
    screenshot(page, "08-viewer-45k")

    # The same fetch at a clinical size (1280x1024, a keyframe every 50 frames): decode and JPEG cost.
    big = write_long_video(tmp_path / "big.mp4", frames=BIG_FRAMES, size=(1280, 1024))
    registered = subprocess.run([sys.executable, "-m", "tests.browser.long_procedure", str(big), str(BIG_FRAMES),
                                 "1280x1024"], env=server.env, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert registered.returncode == 0, registered.stderr
    big_id = int(registered.stdout.strip().splitlines()[-1])
    page.goto(f"{server.url}/procedures/{big_id}")
    page.wait_for_function("() => document.getElementById('frame').naturalWidth === 1280")
    fetch_big = page.evaluate(MEASURE_FETCH, rng.sample(range(BIG_FRAMES), 30))
    page.locator("#boxes").click(position={"x": 3, "y": 3})
    page.keyboard.press(" ")
    page.wait_for_timeout(3000)
    page.keyboard.press(" ")
    played_big = int(page.get_attribute("#frame", "data-index"))

    figures = {
        "frames": FRAMES, "tracks": TRACKS, "page_ready_ms": round(ready_ms, 1),
        "timeline_first_draw_ms": round(first_draw, 2), "api_fetch_ms": resources,
        "timeline_redraw_ms_median": round(_pct(redraws, 0.5), 2), "timeline_redraw_ms_max": round(max(redraws), 2),
        "frame_fetch_cold_ms_p50": round(_pct(fetch_cold, 0.5), 1), "frame_fetch_cold_ms_p95": round(_pct(fetch_cold, 0.95), 1),
        "frame_fetch_cached_ms_p95": round(_pct(fetch_warm, 0.95), 1),
        "frame_fetch_1280x1024_cold_ms_p50": round(_pct(fetch_big, 0.5), 1),
        "frame_fetch_1280x1024_cold_ms_p95": round(_pct(fetch_big, 0.95), 1),
        "step_f_ms_p50": round(_pct(steps, 0.5), 1), "step_f_ms_p95": round(_pct(steps, 0.95), 1),
        "playback_fps": round(played / 3.0, 1), "playback_1280x1024_fps": round(played_big / 3.0, 1),
        "machine": f"{platform.machine()} {platform.processor() or ''} cpus={__import__('os').cpu_count()}".strip(),
    }
    out = REPO / "test-artifacts" / "perf-45k.json"
    out.write_text(json.dumps(figures, indent=2))
    print("\n45k-frame UI figures (" + figures["machine"] + ")")
    for k, v in figures.items():
        print(f"  {k:28s} {v}")
    assert len(fetch_cold) == 60 and not page.errors, page.errors
