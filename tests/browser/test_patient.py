"""The patient page in a real browser over a real server and worker: two app.synth examinations of one colon are
put under one patient by typing its key, the later one is linked to the earlier (a job, with its
progress), the node timelines are shown aligned, and a cross-examination pair is decided with the
procedure review's key (R). The key never reaches a URL, the page afterwards or the server's log."""

from __future__ import annotations

import pytest

from tests.browser.conftest import SCREENSHOTS, log_in, wait_idle
from tests.utils.examinations import prompts, two_examinations

pytestmark = pytest.mark.browser
KEY = "HOSP-7731-browser"


def _examination(page, server, headers, truth, name):
    created = page.request.post(f"{server.url}/api/procedures?filename={name}.mp4", data=truth.video_path.read_bytes(),
                                headers={**headers, "Content-Type": "application/octet-stream"})
    assert created.status == 201, created.text()
    pid = created.json()["procedure"]["id"]
    wait_idle(page, server, pid)
    for frame, box in prompts(truth):
        assert page.request.post(f"{server.url}/api/procedures/{pid}/prompts", data={"frame": frame, "box": box},
                                 headers=headers).status == 201
    assert page.request.post(f"{server.url}/api/procedures/{pid}/tracking", data={}, headers=headers).ok
    wait_idle(page, server, pid, timeout=400)
    return pid


def test_two_examinations_as_one_history_and_a_decision_across_them(page, server, tmp_path):
    urls = []
    page.on("request", lambda r: urls.append(r.url))
    log_in(page, server)
    headers = {"X-CSRF-Token": page.get_attribute('meta[name="csrf-token"]', "content")}
    a, b = two_examinations(tmp_path)
    earlier = _examination(page, server, headers, a, "earlier")
    later = _examination(page, server, headers, b, "later")

    for pid in (earlier, later):
        page.goto(f"{server.url}/procedures/{pid}/patient")
        page.get_by_text("belongs to no patient").wait_for()
        page.get_by_label("Patient key").fill(KEY)
        page.get_by_role("button", name="Link to patient").click()
        page.locator("[data-testid=patient-id]").wait_for()
        assert page.get_by_label("Patient key").input_value() == ""
    page.get_by_role("button", name=f"Link to #{earlier}").click()
    page.wait_for_function("() => document.querySelector('#patient-status').textContent.includes('Linked')",
                           timeout=180_000)
    # aligned: the earlier's entry-map nodes on top, the later's nodes each under its match
    page.locator(f"[data-testid=earlier-{earlier}] .align-node").first.wait_for()
    top = page.locator(f"[data-testid=earlier-{earlier}] .align-node")
    assert top.count() >= 1
    placed = page.locator(f"[data-testid=later-{later}] .align-node.later")
    for i in range(placed.count()):
        a_node = placed.nth(i).get_attribute("data-a")
        column = page.evaluate("([a, b]) => { const t = [...document.querySelectorAll(a)].findIndex((n) => n.textContent === b);"
                               " return t; }", [f"[data-testid=earlier-{earlier}] .align-node", a_node])
        stack = placed.nth(i).evaluate("(n) => [...n.parentElement.parentElement.children].indexOf(n.parentElement)")
        assert column == stack
    assert page.locator(".history").count() >= 1
    page.locator("[data-testid=xpair]").wait_for()
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "patient_page.png"), full_page=True)

    page.locator("body").click(position={"x": 5, "y": 5})
    page.keyboard.press("r")
    page.wait_for_function("() => document.querySelector('#xreview-status').textContent.includes('Rejected')")
    patient = page.request.get(f"{server.url}/api/procedures/{later}/patient").json()["patient_id"]
    link = page.request.get(f"{server.url}/api/patients/{patient}/links/{earlier}/{later}").json()
    assert link["decisions"][-1]["action"] == "reject"
    page.keyboard.press("u")
    page.wait_for_function("() => document.querySelector('#xreview-status').textContent.includes('Undone')")

    assert KEY not in page.content()
    assert not [u for u in urls if KEY.lower() in u.lower()]
    assert KEY.lower() not in server.log.read_text().lower()
    assert not page.errors, page.errors
