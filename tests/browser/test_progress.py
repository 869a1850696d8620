"""Progress wherever a person waits, in real Chromium: the upload (bytes, rate, time left, and resumed
from what the server already holds), each stage with its part jobs grouped under it ("tracking 3 of 3
tracks done"), and the lesion record export. The network is slowed through the DevTools protocol so
that the transfers last long enough to be watched. Screenshots go to test-artifacts/screenshots/."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from tests.browser.conftest import SCREENSHOTS, log_in, screenshot
from tests.utils.videos import blob_box, write_blob_video

pytestmark = pytest.mark.browser

CHUNK = 8 * 1024 * 1024  # app/static/js/upload.js

# Records what a progress view showed: every text and bar value it took, in order.
WATCH = """(id) => {
  const node = document.getElementById(id);
  window.__seen = window.__seen || {};
  const seen = window.__seen[id] = [];
  const note = () => {
    const bar = node.querySelector("progress"), text = node.querySelector(".progress-text");
    if (!bar) return;
    seen.push({ text: text ? text.textContent : "", value: bar.hasAttribute("value") ? bar.value : null,
                valuetext: bar.getAttribute("aria-valuetext"), hidden: node.hidden });
  };
  new MutationObserver(note).observe(node, { subtree: true, childList: true, characterData: true, attributes: true });
}"""


def _noise_video(path: Path, frames: int = 40, size: tuple[int, int] = (320, 240)) -> Path:
    """Lossless noise does not compress: a real, valid video of more than one upload chunk."""
    import av

    rng = np.random.default_rng(3)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=25, options={"crf": "0", "preset": "ultrafast"})
        stream.width, stream.height, stream.pix_fmt = size[0], size[1], "yuv444p"
        for _ in range(frames):
            frame = av.VideoFrame.from_ndarray(rng.integers(0, 256, (size[1], size[0], 3), np.uint8), format="rgb24")
            container.mux(stream.encode(frame))
        container.mux(stream.encode())
    return path


def _throttle(page, *, upload: float = -1, download: float = -1):
    """Bytes per second (-1: no limit) for this page's requests."""
    cdp = page.context.new_cdp_session(page)
    cdp.send("Network.enable")
    cdp.send("Network.emulateNetworkConditions", {"offline": False, "latency": 20,
                                                  "uploadThroughput": upload, "downloadThroughput": download})
    return cdp


def _csrf(page) -> str:
    return page.get_attribute('meta[name="csrf-token"]', "content")


def _seen(page, node_id: str) -> list[dict]:
    return page.evaluate(f"() => window.__seen[{json.dumps(node_id)}]")


def _settled(page, server, pid: int, timeout: float = 240.0) -> list[dict]:
    """Until no job of the procedure is queued, running or waiting for its parts."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = page.request.get(f"{server.url}/api/procedures/{pid}/jobs").json()["data"]
        if jobs and not any(j["status"] in ("queued", "running", "waiting") for j in jobs):
            return jobs
        time.sleep(0.5)
    raise AssertionError(f"jobs still under way after {timeout} s: {jobs}\n{server.log.read_text()[-2000:]}")


def test_upload_shows_bytes_rate_and_time_left_and_resumes_from_the_server_offset(page, server, tmp_path):
    log_in(page, server)
    video = _noise_video(tmp_path / "noise.mp4")
    size = video.stat().st_size
    assert size > CHUNK + 2_000_000, size
    page.set_input_files("#upload-file", str(video))
    page.fill("#upload-name", "Noise, resumed")

    # An earlier try got its first chunk through, then the tab was closed: the server holds 8 MiB and
    # the browser remembers the upload under the file's name, size and date.
    headers = {"X-CSRF-Token": _csrf(page)}
    upload = page.request.post(f"{server.url}/api/uploads", headers=headers,
                               data={"filename": video.name, "size": size, "name": "Noise, resumed"}).json()
    put = page.request.put(f"{server.url}/api/uploads/{upload['id']}", data=video.read_bytes()[:CHUNK],
                           headers={**headers, "Content-Range": f"bytes 0-{CHUNK - 1}/{size}",
                                    "Content-Type": "application/octet-stream"})
    assert put.json()["offset"] == CHUNK
    page.evaluate("""(id) => { const f = document.getElementById('upload-file').files[0];
                     localStorage.setItem(`lesionmap.upload:${f.name}:${f.size}:${f.lastModified}`, id); }""", upload["id"])

    ranges: list[str] = []
    page.on("request", lambda r: r.method == "PUT" and ranges.append(r.headers.get("content-range", "")))
    page.evaluate(WATCH, "upload-progress")
    _throttle(page, upload=1_000_000)
    page.get_by_role("button", name="Upload").click()
    page.wait_for_function("() => { const b = document.querySelector('#upload-progress progress'); "
                           "return b && b.value > 0.75 && b.value < 0.97; }")
    screenshot(page, "progress-01-upload")
    page.wait_for_function("() => document.getElementById('upload-status').textContent === 'uploaded'", timeout=120_000)

    # Only what the server lacked was sent, from its offset, in one more chunk.
    assert ranges == [f"bytes {CHUNK}-{size - 1}/{size}"], ranges
    seen = _seen(page, "upload-progress")
    sending = [s for s in seen if s["value"] is not None and CHUNK / size < s["value"] < 1]
    assert len(sending) >= 3, seen  # the bar moved while the chunk was sent, not only when it ended
    values = [s["value"] for s in seen if s["value"] is not None]
    assert values == sorted(values) and values[0] == pytest.approx(CHUNK / size, abs=1e-3)
    assert any("resumed from an earlier upload" in s["text"] for s in seen)
    mb = f"{size / 1e6:.1f} MB"
    assert any(f" of {mb}" in s["text"] and "/s" in s["text"] and "left" in s["text"] for s in sending), seen
    assert any(s["valuetext"] and s["valuetext"].endswith("%") for s in sending)
    assert any(s["value"] is None and "checking the video" in s["text"] for s in seen)  # the server's check
    assert page.locator("#upload-progress").is_hidden()
    assert page.evaluate("() => Object.keys(localStorage).filter((k) => k.startsWith('lesionmap.upload:'))") == []
    page.locator("tr[data-procedure]", has_text="Noise, resumed").wait_for()


def test_a_dropped_chunk_is_sent_again_after_a_pause(page, server, tmp_path):
    log_in(page, server)
    video = write_blob_video(tmp_path / "dropped.mp4", frames=20)
    page.set_input_files("#upload-file", str(video))
    page.fill("#upload-name", "Dropped once")
    tries = []

    def drop_the_first(route):
        if route.request.method != "PUT":
            return route.continue_()
        tries.append(route.request.headers.get("content-range"))
        return route.abort("connectionreset") if len(tries) == 1 else route.continue_()

    page.route("**/api/uploads/*", drop_the_first)
    page.evaluate(WATCH, "upload-progress")
    page.get_by_role("button", name="Upload").click()
    page.wait_for_function("() => document.getElementById('upload-status').textContent === 'uploaded'", timeout=60_000)
    size = video.stat().st_size
    assert tries == [f"bytes 0-{size - 1}/{size}"] * 2
    assert any("connection lost, trying again in 2 s (1 of 8)" in s["text"] for s in _seen(page, "upload-progress"))
    page.locator("tr[data-procedure]", has_text="Dropped once").wait_for()


@pytest.fixture(scope="module")
def tracked(browser, server, tmp_path_factory):
    """A procedure with three boxes, tracked: its tracking and local3d stages each ran three part jobs."""
    context = browser.new_context()
    page = context.new_page()
    log_in(page, server)
    video = write_blob_video(tmp_path_factory.mktemp("parts") / "three.mp4", frames=45, hidden=range(14, 22))
    headers = {"X-CSRF-Token": _csrf(page)}
    pid = page.request.post(f"{server.url}/api/procedures?filename=three.mp4", headers=headers,
                            data=video.read_bytes()).json()["procedure"]["id"]
    _settled(page, server, pid)
    for frame in (6, 28, 40):
        created = page.request.post(f"{server.url}/api/procedures/{pid}/prompts", headers=headers,
                                    data={"frame": frame, "box": blob_box(frame)})
        assert created.status == 201, created.text()
    assert page.request.post(f"{server.url}/api/procedures/{pid}/tracking", headers=headers, data={}).status == 202
    jobs = _settled(page, server, pid)
    context.close()
    return pid, jobs


def test_part_jobs_are_grouped_under_their_stage(page, server, tracked):
    pid, jobs = tracked
    stage_of = {j["id"]: j["stage"] for j in jobs}
    parts = {}
    for j in jobs:
        if j["parent_id"] is not None:
            parts.setdefault(stage_of[j["parent_id"]], []).append(j)
    assert {k: len(v) for k, v in parts.items()} == {"tracking": 3, "local3d": 3}, jobs
    log_in(page, server)
    page.goto(f"{server.url}/procedures/{pid}")
    for stage in ("tracking", "local3d"):
        badge = page.locator(f"#jobs .job[data-stage='{stage}'][data-status='done']")
        badge.wait_for()
        assert badge.locator(".parts-summary").inner_text() == f"{stage} 3 of 3 tracks done"
        segments = badge.locator(".part[role='progressbar']")
        assert segments.count() == 3
        assert [segments.nth(i).get_attribute("aria-valuenow") for i in range(3)] == ["100"] * 3
    assert page.locator("#jobs .job[data-stage$='.prompt'], #jobs .job[data-stage$='.track']").count() == 0
    # The procedure list groups them the same way.
    page.goto(f"{server.url}/")
    row = page.locator(f"tr[data-procedure='{pid}']")
    row.locator(".job[data-stage='tracking'] .parts-summary").wait_for()
    assert row.locator(".job").count() == len({j["stage"] for j in jobs if j["parent_id"] is None})
    screenshot(page, "progress-04-procedures")


def test_a_stage_under_way_shows_each_part(page, server, tracked):
    """The moment a real run passes too fast to catch: the tracking job waits for four part jobs in four
    states (the jobs answer is replaced in the browser; the page code is the real one)."""
    pid, _ = tracked
    now = "2026-01-01T00:00:00"
    base = {"procedure_id": pid, "attempts": 1, "max_attempts": 2, "cancel_requested": False, "error": None,
            "engine_name": None, "engine_version": None, "heartbeat_at": now, "created_at": now,
            "started_at": now, "finished_at": None, "message": ""}
    answer = [
        {**base, "id": 900, "parent_id": None, "stage": "ingest", "status": "done", "progress": 1.0, "params": {},
         "message": "45 frames"},
        {**base, "id": 901, "parent_id": None, "stage": "tracking", "status": "waiting", "progress": 0.95 * 1.9 / 4,
         "params": {}, "message": "1 of 4 part jobs done"},
        {**base, "id": 902, "parent_id": 901, "stage": "tracking.prompt", "status": "done", "progress": 1.0,
         "params": {"prompt_id": 11}, "message": "prompt at frame 6: 14 frames tracked"},
        {**base, "id": 903, "parent_id": 901, "stage": "tracking.prompt", "status": "running", "progress": 0.4,
         "params": {"prompt_id": 12}, "message": "frame 31"},
        {**base, "id": 904, "parent_id": 901, "stage": "tracking.prompt", "status": "queued", "progress": 0.0,
         "params": {"prompt_id": 13}},
        {**base, "id": 905, "parent_id": 901, "stage": "tracking.prompt", "status": "failed", "progress": 0.5,
         "params": {"prompt_id": 14}, "error": "RuntimeError: the tracker lost the box\nTraceback..."},
    ]
    log_in(page, server)
    page.route(f"**/api/procedures/{pid}/jobs", lambda route: route.fulfill(
        status=200, content_type="application/json", body=json.dumps({"data": answer, "count": len(answer)})))
    page.goto(f"{server.url}/procedures/{pid}")
    badge = page.locator("#jobs .job[data-stage='tracking']")
    badge.wait_for()
    assert badge.get_attribute("data-status") == "waiting"
    assert badge.locator(".parts-summary").inner_text() == "tracking 1 of 4 tracks done, 1 running, 1 failed"
    assert badge.locator(".pct").inner_text() == "45 %"
    assert "of 4 tracks done" in badge.locator("progress").get_attribute("aria-valuetext")
    segments = badge.locator(".part")
    assert [segments.nth(i).get_attribute("data-status") for i in range(4)] == ["done", "running", "queued", "failed"]
    assert [segments.nth(i).get_attribute("aria-valuenow") for i in range(4)] == ["100", "40", "0", "50"]
    assert segments.nth(1).get_attribute("title") == "box #12: running 40 % · frame 31"
    assert segments.nth(3).get_attribute("title") == "box #14: failed · RuntimeError: the tracker lost the box"
    # One Cancel for the stage (it cancels the parts); none per part.
    assert badge.get_by_role("button").all_inner_texts() == ["Cancel"]
    assert page.locator("#jobs .job").count() == 2
    screenshot(page, "progress-02-viewer-parts")
    # The poller redraws the badge, so an element screenshot may find it detached: clip the page instead.
    page.screenshot(path=str(SCREENSHOTS / "progress-02-parts-badge.png"), clip=badge.bounding_box())
    # The badges are redrawn at each poll and are no live region; a stage's change of state is said
    # once, in a status line for screen readers.
    assert page.locator("#jobs").get_attribute("aria-live") is None
    for job in answer[1:]:
        job.update(status="done", progress=1.0, error=None)
    answer[1]["message"] = "4 track(s)"
    page.wait_for_function("() => document.querySelector('#jobs + .sr-only[role=status]').textContent === 'tracking: done'")
    assert badge.locator(".parts-summary").inner_text() == "tracking 4 of 4 tracks done"


def test_export_shows_the_wait_and_the_download(page, server, tracked):
    pid, _ = tracked
    log_in(page, server)
    page.goto(f"{server.url}/procedures/{pid}/lesions")
    page.wait_for_selector(".lesion")
    size = len(page.request.get(f"{server.url}/api/procedures/{pid}/record").body())
    page.evaluate(WATCH, "export-progress")
    _throttle(page, download=max(1000, size // 3))  # about three seconds of transfer
    with page.expect_download() as download:
        page.get_by_role("button", name="Export JSON").click()
        page.wait_for_function("() => { const b = document.querySelector('#export-progress progress'); "
                               "return b && b.hasAttribute('value') && b.value > 0.2 && b.value < 1; }")
        screenshot(page, "progress-03-export")
    record = json.loads(Path(download.value.path()).read_text())
    assert record["schema"].startswith("lesionmap.record") and len(record["lesions"]) >= 1
    page.wait_for_selector("#export-status.ok")
    assert "lesion(s)" in page.inner_text("#export-status")
    seen = _seen(page, "export-progress")
    assert seen[0]["value"] is None and "building the record" in seen[0]["text"]
    moving = [s for s in seen if s["value"] is not None and 0 < s["value"] < 1]
    assert len(moving) >= 2 and all(" of " in s["text"] for s in moving), seen
    assert page.locator("#export-progress").is_hidden()
    assert page.get_by_role("button", name="Export JSON").is_enabled()
