"""Text with a NUL or another control character is refused with a 422 naming the field, wherever text
comes in (JSON body, query, form, JSON import), and nothing of it is stored. PostgreSQL refuses U+0000 in
text and JSON, so before these checks such a value was a 500 there and a stored oddity on SQLite; the
scale-out check runs this file on PostgreSQL too."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session, func, select

from app.core.db import get_engine
from app.models import Procedure
from tests.utils.users import PASSWORD, login, new_user


def _names(response) -> set[str]:
    """Every field a 422 names: the last step of each error's loc, or the problems of an import."""
    detail = response.json()["detail"]
    if isinstance(detail, dict):
        return {str(p) for problem in detail["problems"] for p in problem}
    return {str(e["loc"][-1]) for e in detail}


def _procedures() -> int:
    with Session(get_engine()) as session:
        return session.exec(select(func.count()).select_from(Procedure)).one()


@pytest.mark.parametrize("email", ["nobody\x00@example.org", "a\x01b@example.org", "tab\t@example.org"])
def test_a_control_character_in_the_login_email_is_a_422_naming_it(anon, email):
    response = anon.post("/api/login", json={"email": email, "password": "whatever-it-is"})
    assert response.status_code == 422, response.text
    assert "email" in _names(response) and "control character" in response.text


def test_a_nul_in_the_login_form_is_refused(anon):
    anon.get("/login")
    response = anon.post("/login", data={"email": "a\x00@example.org", "password": "x", "csrf_token": ""})
    assert response.status_code == 422 and "email" in _names(response)


def test_a_nul_in_a_new_password_is_refused(client):
    response = client.post("/api/me/password", json={"current_password": PASSWORD,
                                                      "new_password": "long-enough\x00"})
    assert response.status_code == 422 and "new_password" in _names(response)


@pytest.mark.parametrize("params", [{"filename": "clip\x00.mp4"}, {"filename": "clip.mp4", "name": "a\x00b"},
                                    {"filename": "clip.mp4", "name": "line\nbreak"}])
def test_a_nul_in_the_upload_name_or_filename_is_refused_and_nothing_is_kept(client, video, data_dir, params):
    before, videos = _procedures(), set((data_dir / "videos").glob("*"))
    response = client.post("/api/procedures", params=params, content=video)
    assert response.status_code == 422, response.text
    assert set(params) & _names(response)
    assert _procedures() == before and set((data_dir / "videos").glob("*")) == videos


@pytest.mark.parametrize("body", [{"filename": "clip\x00.mp4", "size": 10},
                                  {"filename": "clip.mp4", "size": 10, "name": "\x00"}])
def test_a_nul_in_a_resumable_upload_is_refused(client, body, no_upload_leftovers):
    response = client.post("/api/uploads", json=body)
    assert response.status_code == 422 and {"filename", "name"} & _names(response)


def test_a_nul_in_a_json_import_label_is_a_named_problem(client, procedure):
    pid = procedure["id"]
    response = client.post(f"/api/procedures/{pid}/prompts/json",
                           json=[{"frame": 1, "box": [1, 1, 9, 9], "label": "ok"},
                                 {"frame": 2, "box": [1, 1, 9, 9], "label": "pol\x00yp"}])
    assert response.status_code == 422, response.text
    assert response.json()["detail"]["problems"] == [
        ["body[1]", "label holds the control character U+0000 at position 3; text may not hold control characters"]]
    assert client.get(f"/api/procedures/{pid}/prompts").json() == []


@pytest.mark.parametrize("method, path", [("post", "/api/procedures/{pid}/prompts"), ("patch", "/api/prompts/{prompt}")])
def test_a_nul_in_a_drawn_label_is_refused(client, procedure, method, path):
    pid = procedure["id"]
    prompt = client.post(f"/api/procedures/{pid}/prompts", json={"frame": 1, "box": [1, 1, 9, 9]}).json()["id"]
    response = getattr(client, method)(path.format(pid=pid, prompt=prompt),
                                       json={"frame": 1, "box": [1, 1, 9, 9], "label": "\x00"})
    assert response.status_code == 422 and "label" in _names(response)


@pytest.mark.parametrize("query", ["action", "target_type"])
def test_a_nul_in_an_audit_filter_is_refused(app, query):
    with TestClient(app) as admin:
        login(admin, new_user("admin"))
        response = admin.get("/api/audit", params={query: "login\x00"})
    assert response.status_code == 422 and query in _names(response)


def test_an_audit_filter_without_controls_still_filters(app):
    with TestClient(app) as admin:
        login(admin, new_user("admin"))
        response = admin.get("/api/audit", params={"action": "login"})
    assert response.status_code == 200 and {e["action"] for e in response.json()} <= {"login"}


def test_a_decision_note_keeps_its_line_breaks_but_not_a_nul(client, seen_twice):
    url = f"/api/procedures/{seen_twice}/identity/decisions"
    pair = client.get(f"/api/procedures/{seen_twice}/identity/pairs").json()[0]
    bad = client.post(url, json={"a": pair["a"], "b": pair["b"], "action": "reject", "note": "seen\x00"})
    assert bad.status_code == 422 and "note" in _names(bad)
    bad_key = client.post(url, json={"a": pair["a"], "b": pair["b"], "action": "reject", "a_key": "k\x00"})
    assert bad_key.status_code == 422 and "a_key" in _names(bad_key)
    good = client.post(url, json={"a": pair["a"], "b": pair["b"], "action": "reject", "note": "two\n\tlines"})
    assert good.status_code == 201, good.text
    assert good.json()["decision"]["note"] == "two\n\tlines"


def test_a_nul_in_a_job_stage_or_a_variant_is_refused(client, procedure):
    pid = procedure["id"]
    response = client.post(f"/api/procedures/{pid}/jobs", json={"stage": "topology\x00"})
    assert response.status_code == 422 and "stage" in _names(response)
    for path in ("assignments", "revisits"):
        response = client.get(f"/api/procedures/{pid}/topology/{path}", params={"variant": "entry\x00"})
        assert response.status_code == 422 and "variant" in _names(response), path
