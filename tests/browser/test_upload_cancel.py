"""Cancelling an upload in real Chromium: the Cancel button aborts the chunk being sent, the server
deletes what it held, the browser forgets the upload (choosing the file again starts from byte 0), and
no procedure comes of it. The network is slowed through the DevTools protocol so that the upload is
still under way when Cancel is pressed."""

from __future__ import annotations

import pytest

from tests.browser.conftest import log_in, screenshot
from tests.browser.test_progress import CHUNK, _noise_video, _throttle

pytestmark = pytest.mark.browser

REMEMBERED = "() => Object.keys(localStorage).filter((k) => k.startsWith('lesionmap.upload:'))"


def test_cancel_stops_the_upload_and_leaves_nothing_on_the_server(page, server, tmp_path):
    log_in(page, server)
    video = _noise_video(tmp_path / "large.mp4", frames=80)
    size = video.stat().st_size
    assert size > 2 * CHUNK, size  # a chunk is done and the next one under way when Cancel is pressed
    cancel = page.get_by_role("button", name="Cancel upload")
    assert cancel.is_hidden()
    page.set_input_files("#upload-file", str(video))
    page.fill("#upload-name", "Cancelled halfway")

    created, puts, failed = [], [], []
    page.on("response", lambda r: r.request.method == "POST" and r.url.endswith("/api/uploads") and created.append(r.json()))
    page.on("request", lambda r: r.method == "PUT" and puts.append(r.headers.get("content-range")))
    page.on("requestfailed", lambda r: r.method == "PUT" and failed.append(r.headers.get("content-range")))
    _throttle(page, upload=2_000_000)
    page.get_by_role("button", name="Upload").click()
    page.wait_for_function(f"() => {{ const b = document.querySelector('#upload-progress progress'); "
                           f"return b && b.value > {(CHUNK + 1_000_000) / size}; }}", timeout=120_000)
    [upload] = created
    part = server.data_dir / "uploads" / f"{upload['id']}.part"
    assert part.stat().st_size >= CHUNK  # the server holds the first chunk
    assert page.evaluate(REMEMBERED) != []  # a reload would resume it
    assert cancel.is_visible()
    screenshot(page, "upload-cancel-01-under-way")
    cancel.click()

    status = page.locator("#upload-status")
    status.filter(has_text="cancelled;").wait_for()
    assert status.inner_text() == "Upload of large.mp4 cancelled; the server kept nothing of it."
    screenshot(page, "upload-cancel-02-cancelled")
    # The chunk under way was aborted, not let run to its end, and none was sent after it.
    assert puts == [f"bytes 0-{CHUNK - 1}/{size}", f"bytes {CHUNK}-{2 * CHUNK - 1}/{size}"], puts
    assert failed == [puts[-1]], failed
    assert cancel.is_hidden() and page.locator("#upload-progress").is_hidden()
    assert page.get_by_role("button", name="Upload").is_enabled()
    assert page.evaluate(REMEMBERED) == []

    # The server holds no upload and made no procedure.
    gone = page.request.get(f"{server.url}/api/uploads/{upload['id']}")
    assert gone.status == 404, gone.text()
    assert sorted(p.name for p in (server.data_dir / "uploads").iterdir()) == []
    procedures = page.request.get(f"{server.url}/api/procedures").json()["data"]
    assert "Cancelled halfway" not in [p["name"] for p in procedures]
    assert page.errors == []
    assert "Traceback" not in server.log.read_text()  # the aborted chunk was answered, not an unhandled error

    # Upload again: a new upload from the first byte, nothing resumed from the cancelled one.
    _throttle(page)
    puts.clear()
    page.get_by_role("button", name="Upload").click()
    page.wait_for_function("() => document.getElementById('upload-status').textContent === 'uploaded'", timeout=120_000)
    assert puts[0] == f"bytes 0-{CHUNK - 1}/{size}" and len(created) == 2 and created[1]["id"] != upload["id"]
    page.locator("tr[data-procedure]", has_text="Cancelled halfway").wait_for()
