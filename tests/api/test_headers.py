"""Security headers and the request body cap: CSP, nosniff, framing, referrer and
`Cache-Control: no-store` on patient data, HSTS in production only; bodies over the cap are 413 while
the video upload routes keep their own cap. The browser test loads every page, Swagger UI and the
framed viser client under the policy and fails on any CSP violation."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core.config import get_settings
from tests.utils.users import PASSWORD, login, new_user
from tests.utils.videos import blob_box, write_blob_video


def _policy(response) -> dict[str, str]:
    parts = (p.strip().split(None, 1) for p in response.headers["content-security-policy"].split(";"))
    return {p[0]: p[1] if len(p) > 1 else "" for p in parts}


def test_patient_data_is_never_cached_and_carries_the_policy(client, procedure):
    pid = procedure["id"]
    for url in ["/api/procedures", f"/api/procedures/{pid}", f"/api/procedures/{pid}/video",
                f"/api/procedures/{pid}/frames/0.jpg", "/", f"/procedures/{pid}", "/openapi.json"]:
        response = client.get(url)
        assert response.status_code == 200, (url, response.text[:200])
        assert response.headers["cache-control"] == "no-store", url
        assert response.headers["x-content-type-options"] == "nosniff", url
        assert response.headers["referrer-policy"] == "no-referrer", url
        assert response.headers["x-frame-options"] == "DENY", url
        policy = _policy(response)
        assert policy["script-src"] == "'self'" and policy["frame-ancestors"] == "'none'", url
        assert policy["object-src"] == "'none'" and "unsafe" not in policy["style-src"], url
        assert "strict-transport-security" not in response.headers


def test_errors_and_the_login_page_carry_the_headers(anon):
    for url, status in [("/api/procedures", 401), ("/login", 200), ("/health", 200)]:
        response = anon.get(url)
        assert response.status_code == status
        assert response.headers["cache-control"] == "no-store" and "content-security-policy" in response.headers


def test_static_assets_may_be_cached_and_viser_may_be_framed_by_us(client):
    css = client.get("/static/css/app.css")
    assert css.status_code == 200 and "no-store" not in css.headers.get("cache-control", "")
    assert css.headers["x-content-type-options"] == "nosniff"
    viser = client.get("/viser-client/")
    assert viser.status_code == 200
    assert _policy(viser)["frame-ancestors"] == "'self'" and viser.headers["x-frame-options"] == "SAMEORIGIN"


def test_swagger_inline_script_is_allowed_by_hash_only(client):
    policy = _policy(client.get("/docs"))
    assert "'sha256-" in policy["script-src"] and "unsafe-inline" not in policy["script-src"]


def _app_with(monkeypatch, **settings):
    from app import main

    configured = get_settings().model_copy(update=settings)
    monkeypatch.setattr(main, "get_settings", lambda: configured)
    return main.create_app()


def test_hsts_in_production_only(monkeypatch):
    app = _app_with(monkeypatch, env="production", secret_key="k" * 40)
    with TestClient(app, base_url="https://testserver") as c:
        hsts = c.get("/health").headers["strict-transport-security"]
    assert hsts.startswith("max-age=31536000")


# --- body cap --------------------------------------------------------------------------------------


def test_a_body_over_the_cap_is_413_by_its_content_length(client, procedure):
    pid = procedure["id"]
    prompts = [{"frame": 1, "box": blob_box(1), "label": "lesion " * 6}] * 20_000  # 1.6 MB of JSON
    response = client.post(f"/api/procedures/{pid}/prompts/json", json=prompts)
    assert response.status_code == 413 and "over the limit of 1048576 bytes" in response.text
    params = client.post(f"/api/procedures/{pid}/jobs", json={"stage": "topology", "params": {"x": "y" * 5_000_000}})
    assert params.status_code == 413
    assert client.get(f"/api/procedures/{pid}/prompts").json() == []
    assert client.get(f"/api/procedures/{pid}/jobs").json()["count"] == 2  # ingest, topology: none added


def test_a_chunked_body_is_cut_off_at_the_cap(client, procedure):
    def chunks():
        yield b'[{"frame": 1, "box": [1, 1, 5, 5], "label": "'
        for _ in range(40):
            yield b"x" * 65536
        yield b'"}]'

    response = client.post(f"/api/procedures/{procedure['id']}/prompts/json", content=chunks(),
                           headers={"content-type": "application/json"})
    assert response.status_code == 413 and "over the limit" in response.text


def test_video_uploads_keep_their_own_cap(monkeypatch, tmp_path):
    app = _app_with(monkeypatch, body_max_bytes=1000)
    video = write_blob_video(tmp_path / "blob.mp4", frames=30).read_bytes()
    assert len(video) > 1000
    with TestClient(app) as c:
        login(c, new_user())
        streamed = c.post("/api/procedures", params={"filename": "blob.mp4"}, content=video)
        assert streamed.status_code == 201, streamed.text
        upload = c.post("/api/uploads", json={"filename": "b.mp4", "size": len(video)}).json()
        put = c.put(f"/api/uploads/{upload['id']}", content=video,
                    headers={"content-range": f"bytes 0-{len(video) - 1}/{len(video)}"})
        assert put.status_code == 200 and put.json()["offset"] == len(video)
        assert c.delete(f"/api/uploads/{upload['id']}").status_code == 204  # the data dir is shared
        assert c.post(f"/api/procedures/{streamed.json()['procedure']['id']}/prompts/json",
                      json=[{"frame": 1, "box": blob_box(1), "label": "x" * 1000}]).status_code == 413


def test_voc_imports_have_their_own_larger_cap(monkeypatch):
    app = _app_with(monkeypatch, body_max_bytes=1000, import_max_bytes=5000)
    with TestClient(app) as c:
        login(c, new_user())
        small = c.post("/api/procedures/1/prompts/voc", files=[("files", ("a.xml", b"x" * 2000, "text/xml"))])
        assert small.status_code != 413
        big = c.post("/api/procedures/1/prompts/voc", files=[("files", ("a.xml", b"x" * 6000, "text/xml"))])
        assert big.status_code == 413


# --- in a browser ----------------------------------------------------------------------------------

CHROMIUM = "/usr/bin/chromium"


@pytest.fixture
def live(app):
    """The app on a loopback port in this process (jobs run inline, huey immediate mode)."""
    import uvicorn

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert server.started
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(timeout=10)


@pytest.mark.browser
def test_pages_swagger_and_viser_load_under_the_policy(live, tmp_path):
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM}")
    email = new_user()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu",
                                                                     "--enable-unsafe-swiftshader"])
        page = browser.new_context(viewport={"width": 1400, "height": 1000}).new_page()
        console: list[str] = []
        page.on("console", lambda m: console.append(m.text))
        page.add_init_script("document.addEventListener('securitypolicyviolation', (e) => "
                             "console.log('CSP-VIOLATION ' + location.pathname + ' ' + e.violatedDirective + ' ' + e.blockedURI "
                             "+ ' ' + e.sourceFile + ':' + e.lineNumber + ' ' + e.sample));")
        page.goto(f"{live}/login")
        page.get_by_label("E-mail").fill(email)
        page.get_by_label("Password").fill(PASSWORD)
        page.get_by_role("button", name="Log in").click()
        page.wait_for_url(f"{live}/")
        csrf = page.locator("meta[name=csrf-token]").get_attribute("content")
        video = write_blob_video(tmp_path / "blob.mp4", frames=30).read_bytes()
        pid = page.request.post(f"{live}/api/procedures?filename=blob.mp4", data=video,
                                headers={"x-csrf-token": csrf}).json()["procedure"]["id"]
        page.request.post(f"{live}/api/procedures/{pid}/prompts", data={"frame": 10, "box": blob_box(10)},
                          headers={"x-csrf-token": csrf})
        tracked = page.request.post(f"{live}/api/procedures/{pid}/tracking", data={}, headers={"x-csrf-token": csrf})
        assert tracked.json()["status"] == "done", tracked.text()

        for path in ["/", f"/procedures/{pid}", f"/procedures/{pid}/lesions", f"/procedures/{pid}/review",
                     f"/procedures/{pid}/reports"]:
            page.goto(f"{live}{path}")
            page.wait_for_load_state("networkidle")
        page.goto(f"{live}/docs")
        # The bundle's own markup: its script and the inline start-up script both ran.
        page.wait_for_selector("#swagger-ui .swagger-ui", state="attached", timeout=30_000)
        # ... and it read the schema: Swagger UI 4 refused OpenAPI 3.1 with "no valid version field".
        page.wait_for_selector("#swagger-ui .opblock", timeout=30_000)
        assert "valid version field" not in page.inner_text("#swagger-ui")

        page.goto(f"{live}/procedures/{pid}")
        page.locator("#track-list").get_by_role("button", name="Show 3D & details").first.click()
        iframe = page.locator("#track-detail iframe.viser")
        iframe.wait_for()
        iframe.scroll_into_view_if_needed()
        page.frame_locator("#track-detail iframe.viser").locator("canvas").first.wait_for(timeout=60_000)
        deadline = time.monotonic() + 60
        while not any("File loaded" in m for m in console) and time.monotonic() < deadline:
            page.wait_for_timeout(250)
        browser.close()
    assert any("File loaded" in m for m in console), console[-10:]
    reports = [m for m in console if m.startswith("CSP-VIOLATION")]
    # The one refusal we keep: viser's Gaussian-splat sorter (an embind WASM module) probes eval at
    # start-up. Splats are never drawn here (point clouds only) and the recording still plays.
    blocked = [m for m in reports if not m.startswith("CSP-VIOLATION /viser-client/ script-src eval ")]
    assert blocked == [], blocked
    assert len(reports) - len(blocked) <= 1, reports
