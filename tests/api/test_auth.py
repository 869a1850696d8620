"""Every route but login, health and static files refuses an anonymous caller."""

from __future__ import annotations

import re

import pytest
from fastapi.routing import APIRoute, iter_route_contexts

from tests.utils.users import PASSWORD, login, new_user

PUBLIC = {("GET", "/health"), ("GET", "/login"), ("POST", "/login"), ("POST", "/api/login")}


def _routes(app):
    for context in iter_route_contexts(app.routes):
        if isinstance(context.route, APIRoute):
            for method in set(context.methods) - {"HEAD"}:
                yield method, context.path


def test_every_route_needs_a_user(app, anon):
    checked = 0
    for method, path in _routes(app):
        if (method, path) in PUBLIC:
            continue
        url = re.sub(r"\{[^}]+\}", "1", path)
        response = anon.request(method, url)
        checked += 1
        if path.startswith(("/api/", "/docs", "/openapi")):
            assert response.status_code in (401, 403), (method, path, response.status_code)
        else:
            assert response.status_code in (303, 403), (method, path, response.status_code)
            if response.status_code == 303:
                assert response.headers["location"].startswith("/login")
    assert checked > 15
    print(f"routes that refuse an anonymous caller: {checked}")


def test_public_routes_answer_anonymously(anon):
    assert anon.get("/health").json()["status"] == "ok"
    assert anon.get("/login").status_code == 200
    assert anon.get("/static/css/app.css").status_code == 200


def test_json_login_and_logout(anon):
    email = new_user()
    assert anon.post("/api/login", json={"email": email, "password": "wrong-password"}).status_code == 401
    login(anon, email)
    me = anon.get("/api/me").json()
    assert me["user"]["email"] == email and me["user"]["role"] == "physician"
    assert "hashed_password" not in me["user"]
    assert anon.post("/api/logout").status_code == 200
    assert anon.get("/api/me").status_code == 401


def test_form_login_needs_the_csrf_token(anon):
    email = new_user()
    page = anon.get("/login").text
    token = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    refused = anon.post("/login", data={"email": email, "password": PASSWORD, "csrf_token": "forged"})
    assert refused.status_code == 403
    page = anon.get("/login").text
    token = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    ok = anon.post("/login", data={"email": email, "password": PASSWORD, "csrf_token": token, "next": "/"})
    assert ok.status_code == 303 and ok.headers["location"] == "/"
    assert anon.get("/").status_code == 200


def test_login_redirect_ignores_foreign_next(anon):
    email = new_user()
    anon.get("/login")
    token = re.search(r'name="csrf_token" value="([^"]+)"', anon.get("/login").text).group(1)
    response = anon.post("/login", data={"email": email, "password": PASSWORD, "csrf_token": token,
                                         "next": "//evil.example/"})
    assert response.headers["location"] == "/"


def test_state_changes_need_the_csrf_header(client):
    del client.headers["X-CSRF-Token"]
    response = client.post("/api/uploads", json={"filename": "a.mp4", "size": 10})
    assert response.status_code == 403 and "CSRF" in response.json()["detail"]


def test_reviewer_is_read_only(anon):
    login(anon, new_user("reviewer"))
    assert anon.get("/api/procedures").status_code == 200
    response = anon.post("/api/uploads", json={"filename": "a.mp4", "size": 10})
    assert response.status_code == 403 and "read-only" in response.json()["detail"]


def test_docs_behind_login(client, anon):
    assert anon.get("/docs").status_code == 401
    assert client.get("/docs").status_code == 200
    assert "/api/procedures" in client.get("/openapi.json").json()["paths"]


def _write_routes(app):
    return sorted((m, p) for m, p in _routes(app) if m not in ("GET", "HEAD", "OPTIONS") and (m, p) not in PUBLIC)


@pytest.fixture
def real_ids(client, tmp_path):
    """Ids of rows that exist, so that a refusal cannot be a 404 for a missing row."""
    from tests.utils.videos import write_video

    token = client.headers["X-CSRF-Token"]
    video = write_video(tmp_path / "walk.mp4", frames=8)
    created = client.post("/api/procedures", params={"filename": "walk.mp4"}, content=video.read_bytes()).json()
    pid = created["procedure"]["id"]
    prompt = client.post(f"/api/procedures/{pid}/prompts", json={"frame": 1, "box": [2, 2, 20, 20]}).json()
    upload = client.post("/api/uploads", json={"filename": "x.mp4", "size": 10}).json()
    yield {"procedure_id": pid, "prompt_id": prompt["id"], "job_id": created["job"]["id"], "upload_id": upload["id"],
           "track_id": 1, "registry_index": 0, "frame": 0}
    # Other tests count what uploads/ holds; the CSRF walk has dropped the client's header by now.
    gone = client.delete(f"/api/uploads/{upload['id']}", headers={"X-CSRF-Token": token})
    assert gone.status_code == 204, gone.text


def _url(path: str, ids: dict) -> str:
    return re.sub(r"\{([^}:]+)(:[^}]*)?\}", lambda m: str(ids.get(m.group(1), 1)), path)


def test_every_write_refuses_a_reviewer(app, real_ids):
    from fastapi.testclient import TestClient

    with TestClient(app, follow_redirects=False) as reviewer:
        login(reviewer, new_user("reviewer"))
        refused = 0
        for method, path in _write_routes(app):
            if path in ("/api/logout", "/logout", "/api/me/password"):
                continue  # a reviewer's own session and password are theirs to end and change
            response = reviewer.request(method, _url(path, real_ids), json={})
            assert response.status_code == 403, (method, path, response.status_code, response.text[:200])
            refused += 1
    assert refused >= 15
    print(f"reviewer writes refused: {refused}")


def test_every_write_needs_the_csrf_token(app, client, real_ids):
    del client.headers["X-CSRF-Token"]
    checked = 0
    for method, path in _write_routes(app):
        response = client.request(method, _url(path, real_ids), json={})
        assert response.status_code == 403, (method, path, response.status_code, response.text[:200])
        checked += 1
    assert checked >= 15
    print(f"writes refused without the CSRF token: {checked}")
