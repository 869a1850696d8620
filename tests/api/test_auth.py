"""Every route but login, health and static files refuses an anonymous caller."""

from __future__ import annotations

import re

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
