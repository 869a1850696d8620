"""Times in the reader's own zone, in real Chromium: the server writes UTC with its zone (…Z), and a
physician whose browser is in Tokyo sees a decision's time in Tokyo time on the review page and the
lesions page, not the UTC figures (which a time without a zone showed as if they were local)."""

from __future__ import annotations

import time
from datetime import datetime, timedelta, timezone

import pytest

from tests.browser.conftest import log_in, screenshot
from tests.utils.videos import blob_box, write_blob_video

pytestmark = pytest.mark.browser

TOKYO = timezone(timedelta(hours=9))  # no daylight saving: the offset is the same on any date


def _en_us(at: datetime) -> str:
    """What Date.toLocaleString() writes in en-US, e.g. 12/17/2026, 10:02:03 AM."""
    hour = at.hour % 12 or 12
    return f"{at.month}/{at.day}/{at.year}, {hour}:{at.minute:02d}:{at.second:02d} {'AM' if at.hour < 12 else 'PM'}"


def _settled(page, server, pid: int, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = page.request.get(f"{server.url}/api/procedures/{pid}/jobs").json()["data"]
        if jobs and not any(j["status"] in ("queued", "running", "waiting") for j in jobs):
            assert all(j["status"] == "done" for j in jobs), jobs
            return
        time.sleep(0.5)
    raise AssertionError(f"jobs still under way after {timeout} s\n{server.log.read_text()[-2000:]}")


def test_a_decision_time_shows_in_the_readers_zone(browser, server, tmp_path):
    context = browser.new_context(viewport={"width": 1400, "height": 1000}, timezone_id="Asia/Tokyo", locale="en-US")
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    log_in(page, server)
    headers = {"X-CSRF-Token": page.get_attribute('meta[name="csrf-token"]', "content")}
    video = write_blob_video(tmp_path / "twice.mp4", frames=36, hidden=range(14, 22))
    pid = page.request.post(f"{server.url}/api/procedures?filename=twice.mp4", headers=headers,
                            data=video.read_bytes()).json()["procedure"]["id"]
    _settled(page, server, pid)
    for frame in (6, 28):
        assert page.request.post(f"{server.url}/api/procedures/{pid}/prompts", headers=headers,
                                 data={"frame": frame, "box": blob_box(frame)}).status == 201
    assert page.request.post(f"{server.url}/api/procedures/{pid}/tracking", headers=headers, data={}).status == 202
    _settled(page, server, pid)
    [pair] = page.request.get(f"{server.url}/api/procedures/{pid}/identity/pairs").json()
    decided = page.request.post(f"{server.url}/api/procedures/{pid}/identity/decisions", headers=headers,
                                data={"a": pair["a"], "b": pair["b"], "action": "confirm"})
    assert decided.status == 201, decided.text()
    at = decided.json()["decision"]["at"]
    assert at.endswith("Z"), at
    shown = _en_us(datetime.fromisoformat(at).astimezone(TOKYO))

    page.goto(f"{server.url}/procedures/{pid}/review")
    cell = page.locator("#decisions tr[data-action='confirm'] td").first
    cell.wait_for()
    # ICU writes a narrow no-break space before AM/PM.
    assert cell.inner_text().replace("\u202f", " ") == shown
    screenshot(page, "local-times-01-review")
    page.goto(f"{server.url}/procedures/{pid}/lesions")
    item = page.locator(".lesion li", has_text="confirm")
    item.wait_for()
    assert item.inner_text().replace("\u202f", " ").startswith(f"{shown} · ")
    assert errors == []
    context.close()
