"""The patient key typed into the upload form in real Chromium: it travels in the completion's body
only, the new procedure is under that patient, and the key is in no URL, no answer and no server log."""

from __future__ import annotations

import pytest

from tests.browser.conftest import log_in
from tests.utils.videos import write_blob_video

pytestmark = pytest.mark.browser
KEY = "HOSP-5518-at-upload"


def test_the_key_given_in_the_upload_form_links_the_procedure(page, server, tmp_path):
    log_in(page, server)
    video = write_blob_video(tmp_path / "keyed.mp4", frames=30)
    urls, bodies, answers = [], [], []
    page.on("request", lambda r: (urls.append(r.url), bodies.append((r.url, r.post_data or ""))))
    page.on("response", lambda r: r.url.endswith("/complete") and answers.append(r.text()))
    page.set_input_files("#upload-file", str(video))
    page.fill("#upload-name", "Keyed at upload")
    page.get_by_label("Patient key").fill(KEY)
    page.get_by_role("button", name="Upload").click()
    page.wait_for_function("() => document.getElementById('upload-status').textContent === 'uploaded'", timeout=60_000)
    assert page.get_by_label("Patient key").input_value() == ""

    [complete] = [body for url, body in bodies if url.endswith("/complete")]
    assert KEY in complete  # the body, where the key belongs
    assert not [u for u in urls if "hosp-5518" in u.lower()]
    assert answers and not [a for a in answers if "hosp-5518" in a.lower()]
    procedures = page.request.get(f"{server.url}/api/procedures").json()["data"]
    [pid] = [p["id"] for p in procedures if p["name"] == "Keyed at upload"]
    assert page.request.get(f"{server.url}/api/procedures/{pid}/patient").json()["patient_id"] is not None
    assert "hosp-5518" not in server.log.read_text().lower()
    assert page.errors == []
