"""Sighting proposals through the API: a lesion seen twice and boxed once gets a proposal on its
second sighting; a physician accepts it (one prompt, however often) or dismisses it (never proposed
again, audited); reviewers and admins cannot decide, and a write without the CSRF token is refused."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlmodel import select

from app.core.db import session_scope
from app.models import AuditEvent, LesionPrompt
from app.pipeline.record import validate_record
from app.values import box_iou
from tests.utils.users import login, new_user
from tests.utils.videos import blob_box, write_blob_video


@pytest.fixture
def boxed_once(client, tmp_path):
    """The blob is seen in frames 0-13 and 22-35 and boxed once, at frame 6: tracking runs, and the
    search after it."""
    video = write_blob_video(tmp_path / "twice.mp4", frames=36, hidden=range(14, 22))
    pid = client.post("/api/procedures", params={"filename": "twice.mp4"}, content=video.read_bytes()
                      ).json()["procedure"]["id"]
    assert client.post(f"/api/procedures/{pid}/prompts", json={"frame": 6, "box": blob_box(6)}).status_code == 201
    job = client.post(f"/api/procedures/{pid}/tracking", json={}).json()
    assert job["status"] == "done", job["error"]
    jobs = {j["stage"]: j for j in client.get(f"/api/procedures/{pid}/jobs").json()["data"]}
    assert jobs["proposals"]["status"] == "done", jobs["proposals"]["error"]
    return pid


def _pending(client, pid):
    return client.get(f"/api/procedures/{pid}/proposals", params={"status": "pending"}).json()


def test_the_second_sighting_is_proposed_with_its_score(client, boxed_once):
    proposals = _pending(client, boxed_once)
    assert proposals, "no proposal"
    best = proposals[0]
    assert best["rank"] == 1 and 22 <= best["frame"] <= 35
    assert box_iou(tuple(best["box"]), tuple(blob_box(best["frame"]))) >= 0.3
    assert set(best["components"]) >= {"appearance", "place", "size"} and 0 < best["score"] <= 1
    assert best["status"] == "pending" and best["decided_by"] is None
    thumbnail = client.get(f"/api/proposals/{best['id']}/thumbnail.jpg")
    assert thumbnail.status_code == 200 and thumbnail.headers["content-type"] == "image/jpeg"
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/api/procedures/{procedure_id}/proposals", "/api/proposals/{proposal_id}/accept",
            "/api/proposals/{proposal_id}/dismiss", "/api/procedures/{procedure_id}/proposals/search"} <= set(paths)


def test_accept_makes_one_prompt_and_a_track_however_often(client, boxed_once):
    proposal = _pending(client, boxed_once)[0]
    first = client.post(f"/api/proposals/{proposal['id']}/accept")
    assert first.status_code == 200, first.text
    body = first.json()
    assert body["proposal"]["status"] == "accepted" and body["proposal"]["decided_by"].startswith("physician-")
    again = client.post(f"/api/proposals/{proposal['id']}/accept").json()
    assert again["prompt_id"] == body["prompt_id"] and again["job_id"] is None
    prompts = client.get(f"/api/procedures/{boxed_once}/prompts").json()
    made = [p for p in prompts if p["source"] == "proposal"]
    assert len(made) == 1 and made[0]["id"] == body["prompt_id"] and made[0]["frame"] == proposal["frame"]
    assert made[0]["track_id"] is not None  # tracked at once
    # what the new track holds now is no longer waiting for a decision
    assert not [p for p in _pending(client, boxed_once)
                if 22 <= p["frame"] <= 35 and box_iou(tuple(p["box"]), tuple(blob_box(p["frame"]))) >= 0.3]
    assert client.post(f"/api/proposals/{proposal['id']}/dismiss").status_code == 409
    record = client.get(f"/api/procedures/{boxed_once}/record").json()
    assert validate_record(record) == []
    entries = [t for les in record["lesions"] for t in les["tracks"] if t["prompt"]["id"] == body["prompt_id"]]
    assert entries and entries[0]["prompt"]["source"] == "proposal"
    said = entries[0]["prompt"]["proposal"]
    assert said["accepted_by"].startswith("physician-") and said["score"] == proposal["score"]
    assert said["accepted_at"].endswith("Z") and said["proposal_id"] == proposal["id"]


def test_a_dismissed_place_is_not_proposed_again(client, boxed_once):
    proposal = _pending(client, boxed_once)[0]
    dismissed = client.post(f"/api/proposals/{proposal['id']}/dismiss")
    assert dismissed.status_code == 200 and dismissed.json()["status"] == "dismissed"
    assert client.post(f"/api/proposals/{proposal['id']}/dismiss").status_code == 200  # idempotent
    assert client.post(f"/api/proposals/{proposal['id']}/accept").status_code == 409
    job = client.post(f"/api/procedures/{boxed_once}/proposals/search", json={})
    assert job.status_code == 201 and job.json()["status"] == "done", job.text
    window = 25
    assert all(abs(p["frame"] - proposal["frame"]) > window for p in _pending(client, boxed_once))
    kept = client.get(f"/api/procedures/{boxed_once}/proposals", params={"status": "dismissed"}).json()
    assert [p["id"] for p in kept] == [proposal["id"]]
    with session_scope(write=False) as session:
        events = session.exec(select(AuditEvent).where(AuditEvent.action == "proposal_dismiss",
                                                       AuditEvent.target_id == proposal["id"])).all()
        assert len(events) == 1 and events[0].detail["frame"] == proposal["frame"]
        assert not session.exec(select(LesionPrompt).where(LesionPrompt.source == "proposal",
                                                           LesionPrompt.procedure_id == boxed_once)).all()


@pytest.mark.parametrize("role", ["reviewer", "admin"])
def test_only_a_physician_decides(app, client, boxed_once, role):
    proposal = _pending(client, boxed_once)[0]
    with TestClient(app) as other:
        login(other, new_user(role))
        for action in ("accept", "dismiss"):
            assert other.post(f"/api/proposals/{proposal['id']}/{action}").status_code == 403
    assert _pending(client, boxed_once)[0]["id"] == proposal["id"]


def test_writes_need_the_csrf_token_and_a_login(app, client, boxed_once):
    proposal = _pending(client, boxed_once)[0]
    token = client.headers.pop("x-csrf-token")
    try:
        assert client.post(f"/api/proposals/{proposal['id']}/accept").status_code == 403
        assert client.post(f"/api/procedures/{boxed_once}/proposals/search", json={}).status_code == 403
    finally:
        client.headers["x-csrf-token"] = token
    with TestClient(app) as anonymous:
        assert anonymous.get(f"/api/procedures/{boxed_once}/proposals").status_code == 401
        assert anonymous.post(f"/api/proposals/{proposal['id']}/dismiss").status_code == 401
    assert client.post("/api/proposals/999999/accept").status_code == 404
    assert client.get(f"/api/procedures/{boxed_once}/proposals", params={"status": "maybe"}).status_code == 422
