"""The physician's whole journey in real Chromium on a tiny procedure with a lesion seen twice: log in,
upload (and a refused upload), wait for Layer 1, draw / move / delete / undo boxes, track, see the
lanes and mask overlay, move the entry cut, open the 3D panel, confirm a pair and undo it, export the
lesion record. A screenshot of each page goes to test-artifacts/screenshots/."""

from __future__ import annotations

import json
import re
import time

import pytest

from tests.browser.conftest import log_in, screenshot, wait_idle
from tests.utils.videos import blob_box, write_blob_video

pytestmark = pytest.mark.browser

SOURCE_W, SOURCE_H = 160, 120


def _to_screen(page, x, y):
    box = page.locator("#boxes").bounding_box()
    return box["x"] + x / SOURCE_W * box["width"], box["y"] + y / SOURCE_H * box["height"]


def _drag(page, start, end):
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move((start[0] + end[0]) / 2, (start[1] + end[1]) / 2, steps=4)
    page.mouse.move(*end, steps=4)
    page.mouse.up()


def _draw_box(page, frame):
    page.locator("#goto").fill(str(frame))
    page.locator("#goto").press("Enter")
    page.wait_for_function(f"() => document.getElementById('frame-wrap').dataset.index === '{frame}'")
    page.locator("#boxes").click(position={"x": 3, "y": 3})  # focus the page, not the number field, so keys reach the viewer
    page.keyboard.press("n")
    x0, y0, x1, y1 = blob_box(frame)
    _drag(page, _to_screen(page, x0, y0), _to_screen(page, x1, y1))
    page.wait_for_selector(f"#prompt-list li:has-text('frame {frame}')")


def _prompt_boxes(page):
    return [re.search(r"\[([\d, ]+)\]", t).group(1) for t in page.locator("#prompt-list li").all_inner_texts()]


def app_errors(page) -> list[str]:
    """Page errors, less the one refusal the CSP keeps on purpose: viser's splat sorter probes eval at
    start-up inside the 3D frame (whose policy is the only one with 'wasm-unsafe-eval'); the recording
    plays regardless (tests/api/test_headers.py)."""
    return [e for e in page.errors if not ("unsafe-eval" in e and "'wasm-unsafe-eval'" in e)]


def test_whole_journey(page, server, tmp_path):
    page.goto(server.url + "/")
    assert "/login" in page.url  # anonymous visitors are sent to the login page
    screenshot(page, "01-login")
    log_in(page, server)

    # A file that is not a video: the refusal is shown, not swallowed.
    bad = tmp_path / "notes.mp4"
    bad.write_text("this is not a video")
    page.set_input_files("#upload-file", str(bad))
    page.get_by_role("button", name="Upload").click()
    page.wait_for_selector("#upload-status.error")
    assert "Upload failed" in page.inner_text("#upload-status")

    video = write_blob_video(tmp_path / "twice.mp4", frames=36, hidden=range(14, 22))
    page.set_input_files("#upload-file", str(video))
    page.fill("#upload-name", "Synthetic blob twice")
    page.get_by_role("button", name="Upload").click()
    page.wait_for_function("() => document.getElementById('upload-status').textContent === 'uploaded'")
    row = page.locator("tr[data-procedure]", has_text="Synthetic blob twice")
    row.locator('.job[data-stage="topology"][data-status="done"]').wait_for(timeout=120_000)
    assert row.locator("progress").count() >= 1
    screenshot(page, "02-procedures")
    pid = int(row.get_attribute("data-procedure"))

    row.get_by_role("link").click()
    page.wait_for_url(f"{server.url}/procedures/{pid}")
    page.wait_for_function("() => document.getElementById('frame').naturalWidth === 160")
    page.wait_for_function("() => document.getElementById('timeline').dataset.points === '36'")

    # Keys: F forward, D back.
    page.locator("#boxes").click(position={"x": 3, "y": 3})
    for _ in range(3):
        page.keyboard.press("f")
    page.keyboard.press("d")
    assert page.input_value("#goto") == "2"

    _draw_box(page, 6)
    _draw_box(page, 28)
    assert len(_prompt_boxes(page)) == 2
    drawn = _prompt_boxes(page)[1]
    x0, y0, x1, y1 = (float(v) for v in drawn.split(", "))
    assert abs(x0 - blob_box(28)[0]) <= 2 and abs(y1 - blob_box(28)[3]) <= 2  # source pixels, not screen pixels

    # Move the selected box, then undo the move; delete it, then undo the deletion.
    cx, cy = _to_screen(page, (x0 + x1) / 2, (y0 + y1) / 2)
    _drag(page, (cx, cy), (cx + 40, cy + 10))
    page.wait_for_function(f"() => !document.getElementById('prompt-list').innerText.includes('[{drawn}]')")
    page.keyboard.press("Control+z")
    page.wait_for_function(f"() => document.getElementById('prompt-list').innerText.includes('[{drawn}]')")
    # Resize by the bottom-right corner handle of the selected box, then undo.
    page.mouse.click(cx, cy)
    _drag(page, _to_screen(page, x1, y1), _to_screen(page, x1 + 12, y1 + 8))
    page.wait_for_function(f"() => !document.getElementById('prompt-list').innerText.includes('[{drawn}]')")
    resized = [float(v) for v in _prompt_boxes(page)[1].split(", ")]
    assert resized[:2] == [x0, y0] and abs(resized[2] - (x1 + 12)) <= 2 and abs(resized[3] - (y1 + 8)) <= 2
    page.keyboard.press("Control+z")
    page.wait_for_function(f"() => document.getElementById('prompt-list').innerText.includes('[{drawn}]')")
    page.locator("#boxes").click(position={"x": 3, "y": 3})
    page.mouse.click(cx, cy)
    page.keyboard.press("Delete")
    page.wait_for_function("() => document.querySelectorAll('#prompt-list li[data-prompt]').length === 1")
    page.keyboard.press("Control+z")
    page.wait_for_function("() => document.querySelectorAll('#prompt-list li[data-prompt]').length === 2")
    assert _prompt_boxes(page)[1] == drawn

    page.keyboard.press("?")
    assert page.locator("#help-overlay").is_visible()
    screenshot(page, "03-viewer-help")
    page.keyboard.press("Escape")
    assert page.locator("#help-overlay").is_hidden()

    page.get_by_role("button", name="Track", exact=True).click()
    page.wait_for_selector("#jobs .job[data-stage='tracking']")
    wait_idle(page, server, pid)
    page.wait_for_function("() => document.querySelectorAll('#lanes .lane').length === 2", timeout=30_000)
    stages = {j["stage"]: j["status"] for j in page.request.get(f"{server.url}/api/procedures/{pid}/jobs").json()["data"]}
    assert stages["tracking"] == stages["local3d"] == stages["identity"] == "done", stages

    # Scrub to a tracked frame: the mask overlay and the track's box are drawn over the frame.
    page.locator("#goto").fill("8")
    page.locator("#goto").press("Enter")
    page.wait_for_selector("#masks img.mask")
    page.wait_for_function("() => [...document.querySelectorAll('#masks img.mask')].every((m) => m.complete && m.naturalWidth > 0)")
    assert page.locator("#boxes rect.track-box").count() == 1

    # Another localization variant redraws the timeline and marks its row in the variant table.
    page.select_option("#variant", "full_tp050")
    page.wait_for_selector("#variant-rows tr.selected:has-text('full_tp050')")
    page.select_option("#variant", "entry_tp050")
    page.wait_for_selector("#variant-rows tr.selected:has-text('entry_tp050')")

    # Timeline: a click jumps the viewer; dragging the entry cut re-runs localization.
    page.locator("#timeline-overlay").scroll_into_view_if_needed()
    canvas = page.locator("#timeline-overlay").bounding_box()
    plot_left, plot_w = canvas["x"] + 44, canvas["width"] - 44 - 12
    page.mouse.click(plot_left + plot_w * 30 / 35, canvas["y"] + canvas["height"] / 2)
    page.wait_for_function("() => document.getElementById('goto').value === '30'")
    # The caption follows the frame shown, which comes after the seek the click started.
    page.wait_for_function("() => document.getElementById('node-caption').textContent.startsWith('Frame 30')")
    page.once("dialog", lambda d: d.accept())
    cut_x = plot_left + plot_w * 18 / 35
    _drag(page, (cut_x, canvas["y"] + 20), (plot_left + plot_w * 24 / 35, canvas["y"] + 20))
    page.wait_for_selector("#jobs .job[data-stage='localize']")
    wait_idle(page, server, pid)
    page.wait_for_function("() => document.getElementById('timeline-info').textContent.includes('cut at frame 24')")

    # 3D panel beside the track.
    page.locator("#track-list").get_by_role("button", name="Show 3D & details").first.click()
    iframe = page.locator("#track-detail iframe.viser")
    iframe.wait_for()
    iframe.scroll_into_view_if_needed()  # Chromium does not animate iframes scrolled out of view
    assert re.search(r"/viser-client/\?playbackPath=/api/tracks/\d+/local3d/cloud\.viser", iframe.get_attribute("src"))
    assert "relative scale" in page.inner_text("#track-detail")
    page.frame_locator("#track-detail iframe.viser").locator("canvas").first.wait_for(timeout=60_000)
    deadline = time.monotonic() + 60
    while not any("File loaded" in m for m in page.console) and time.monotonic() < deadline:
        page.wait_for_timeout(250)  # viser's client logs this once it has read the .viser recording
    assert any("File loaded" in m for m in page.console), page.console[-10:]
    page.wait_for_timeout(6000)  # software WebGL: give the point cloud a few frames to draw
    screenshot(page, "04-viewer")

    # Review: the pair was auto-merged, so the queue is empty and any pair can be reviewed.
    page.goto(f"{server.url}/procedures/{pid}/review")
    page.wait_for_selector("#pair .score")
    assert "queue is empty" in page.inner_text("#queue-note")
    page.wait_for_function("() => [...document.querySelectorAll('#pair img')].every((m) => m.complete && m.naturalWidth > 0)")
    page.keyboard.press("c")
    page.wait_for_selector("#decisions tr[data-action='confirm']")
    assert "Confirmed" in page.inner_text("#review-status")
    page.keyboard.press("u")
    page.wait_for_selector("#decisions tr[data-action='undo']")
    assert "doctor@example.org" in page.inner_text("#decisions")
    page.keyboard.press("c")
    page.wait_for_function("() => document.querySelectorAll('#decisions tr[data-action]').length === 3")
    screenshot(page, "05-review")
    decisions = page.request.get(f"{server.url}/api/procedures/{pid}/identity/decisions").json()
    assert [d["action"] for d in decisions] == ["confirm", "undo", "confirm"]
    assert not any(d["stale"] for d in decisions)

    page.goto(f"{server.url}/procedures/{pid}/lesions")
    page.wait_for_selector(".lesion")
    assert "confirm" in page.inner_text(".lesion") and "undo" in page.inner_text(".lesion")
    assert "physician" in page.inner_text(".lesion .badge.ok")  # the physician's link, marked as such
    with page.expect_download() as download:
        page.get_by_role("button", name="Export JSON").click()
    assert download.value.suggested_filename == f"lesion-record-{pid}.json"
    record = json.loads(open(download.value.path()).read())
    assert record["schema"].startswith("lesionmap.record") and len(record["lesions"]) >= 1
    page.wait_for_selector("#export-status.ok")
    screenshot(page, "06-lesions")

    page.goto(f"{server.url}/procedures/{pid}/reports")
    page.wait_for_selector("#variants table")
    page.wait_for_selector("#quality table")
    page.wait_for_function("() => document.getElementById('scores').dataset.pairs === '1'")
    screenshot(page, "07-reports")
    assert not app_errors(page), page.errors


VOC = """<annotation><filename>{name}</filename><size><width>160</width><height>120</height></size>
<object><name>lesion</name><unique_id>case_1</unique_id>
<bndbox><xmin>{x0}</xmin><ymin>{y0}</ymin><xmax>{x1}</xmax><ymax>{y1}</ymax></bndbox></object></annotation>"""


def test_voc_import_shows_every_problem_then_imports(page, server, tmp_path):
    log_in(page, server)
    video = write_blob_video(tmp_path / "voc.mp4", frames=12)
    token = page.get_attribute('meta[name="csrf-token"]', "content")
    created = page.request.post(f"{server.url}/api/procedures?filename=voc.mp4", data=video.read_bytes(),
                                headers={"X-CSRF-Token": token, "Content-Type": "application/octet-stream"})
    assert created.status == 201, created.text()
    pid = created.json()["procedure"]["id"]
    good = []
    for i in (3, 4):
        path = tmp_path / f"frame_{i:05d}.xml"
        x0, y0, x1, y1 = blob_box(i)
        path.write_text(VOC.format(name=path.name, x0=x0, y0=y0, x1=x1, y1=y1))
        good.append(str(path))
    broken = tmp_path / "frame_00009.xml"
    broken.write_text("<annotation><object>")
    page.goto(f"{server.url}/procedures/{pid}")
    page.set_input_files("#voc-files", [*good, str(broken)])
    page.get_by_role("button", name="Import", exact=True).click()
    problem = page.locator("#voc-status [role=alert] li")
    problem.first.wait_for()
    assert problem.count() == 1 and "frame_00009.xml" in problem.inner_text()
    assert "Nothing imported" in page.inner_text("#voc-status")
    page.set_input_files("#voc-files", good)
    page.get_by_role("button", name="Import", exact=True).click()
    page.wait_for_selector("#voc-status .status-done")
    assert "2 box(es) read, 1 prompt(s) created" in page.inner_text("#voc-status")
    page.wait_for_selector("#prompt-list li:has-text('frame 3')")
    assert "voc (case_1)" in page.inner_text("#prompt-list")
    assert page.input_value("#goto") == "3"  # the viewer went to the imported box
    assert page.locator("#boxes rect.prompt-box").count() == 1
    assert not app_errors(page), page.errors
