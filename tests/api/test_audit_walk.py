"""Who may do what, and that the audit log names who did it. Every state-changing route is walked once
with a successful request by one physician, and each answer must have added an audit event naming that
physician; a route the walk does not know fails the test, so a new write route has to say how it is
audited. Role and CSRF refusals for every write are walked in test_auth.py."""

from __future__ import annotations

import re

from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.testclient import TestClient
from sqlmodel import func, select

from app.core.db import session_scope
from app.models import AuditEvent, CrossLink, Job, LesionPrompt, SightingProposal
from tests.api.test_prompts_tracks import _voc
from tests.utils.users import PASSWORD, login, new_user
from tests.utils.videos import blob_box, write_video

# Not audited, with the reason.
UNAUDITED = {"PUT /api/uploads/{upload_id}": "a chunk of an upload whose start, completion and discard are audited"}


def _write_routes(app) -> set[str]:
    return {f"{m} {c.path}" for c in iter_route_contexts(app.routes) if isinstance(c.route, APIRoute)
            for m in set(c.methods) - {"GET", "HEAD", "OPTIONS"}}


class Walk:
    def __init__(self, client: TestClient, user_id: int):
        self.client, self.user_id, self.seen = client, user_id, set()
        self.last = self._newest()

    @staticmethod
    def _newest() -> int:
        with session_scope(write=False) as session:
            return session.exec(select(func.max(AuditEvent.id))).one() or 0

    def __call__(self, method: str, template: str, url: str, **kwargs):
        response = self.client.request(method, url, **kwargs)
        label = f"{method} {template}"
        assert response.status_code < 400, (label, response.status_code, response.text[:300])
        with session_scope(write=False) as session:
            events = session.exec(select(AuditEvent).where(AuditEvent.id > self.last)).all()
        self.last = max([self.last, *(e.id for e in events)])
        if label not in UNAUDITED:
            assert any(e.user_id == self.user_id for e in events), (label, [(e.action, e.user_id) for e in events])
        self.seen.add(label)
        return response


def test_every_write_is_audited_with_the_user_who_made_it(app, client, seen_twice, tmp_path):
    me = client.get("/api/me").json()["user"]
    walk = Walk(client, me["id"])
    pid = seen_twice
    video = write_video(tmp_path / "walk.mp4", frames=8).read_bytes()

    made = walk("POST", "/api/procedures", "/api/procedures", params={"filename": "walk.mp4"}, content=video)
    upload = walk("POST", "/api/uploads", "/api/uploads", json={"filename": "w.mp4", "size": len(video)}).json()
    walk("PUT", "/api/uploads/{upload_id}", f"/api/uploads/{upload['id']}", content=video,
         headers={"Content-Range": f"bytes 0-{len(video) - 1}/{len(video)}"})
    walk("POST", "/api/uploads/{upload_id}/complete", f"/api/uploads/{upload['id']}/complete")
    dropped = client.post("/api/uploads", json={"filename": "d.mp4", "size": 10}).json()
    walk("DELETE", "/api/uploads/{upload_id}", f"/api/uploads/{dropped['id']}")

    prompt = walk("POST", "/api/procedures/{procedure_id}/prompts", f"/api/procedures/{pid}/prompts",
                  json={"frame": 10, "box": blob_box(10)}).json()
    walk("PATCH", "/api/prompts/{prompt_id}", f"/api/prompts/{prompt['id']}", json={"label": "moved"})
    walk("DELETE", "/api/prompts/{prompt_id}", f"/api/prompts/{prompt['id']}")
    walk("POST", "/api/procedures/{procedure_id}/prompts/json", f"/api/procedures/{pid}/prompts/json",
         json=[{"frame": 12, "box": blob_box(12)}])
    walk("POST", "/api/procedures/{procedure_id}/prompts/voc", f"/api/procedures/{pid}/prompts/voc",
         files=[("files", _voc("frame_00003.xml", [40, 40, 60, 60]))])
    walk("POST", "/api/procedures/{procedure_id}/tracking", f"/api/procedures/{pid}/tracking", json={})
    walk("POST", "/api/procedures/{procedure_id}/jobs", f"/api/procedures/{pid}/jobs", json={"stage": "identity"})
    walk("POST", "/api/procedures/{procedure_id}/topology/cut", f"/api/procedures/{pid}/topology/cut",
         json={"video_frame": 20})
    pair = client.get(f"/api/procedures/{pid}/identity/pairs").json()[0]
    walk("POST", "/api/procedures/{procedure_id}/identity/decisions", f"/api/procedures/{pid}/identity/decisions",
         json={"a": pair["a"], "b": pair["b"], "action": "confirm", "a_key": pair["a_key"], "b_key": pair["b_key"]})

    with session_scope() as session:  # two proposals, as the sightings search leaves them
        source = session.exec(select(LesionPrompt).where(LesionPrompt.procedure_id == pid)).first()
        proposals = [SightingProposal(procedure_id=pid, source_prompt_id=source.id, frame=frame, x0=5, y0=5, x1=20,
                                      y1=20, score=0.9, rank=rank) for rank, frame in ((1, 30), (2, 33))]
        session.add_all(proposals)
        session.flush()
        accept_id, dismiss_id = (p.id for p in proposals)
    walk("POST", "/api/proposals/{proposal_id}/accept", f"/api/proposals/{accept_id}/accept")
    walk("POST", "/api/proposals/{proposal_id}/dismiss", f"/api/proposals/{dismiss_id}/dismiss")
    walk("POST", "/api/procedures/{procedure_id}/proposals/search", f"/api/procedures/{pid}/proposals/search", json={})
    made_id = made.json()["procedure"]["id"]
    patient = walk("POST", "/api/procedures/{procedure_id}/patient", f"/api/procedures/{pid}/patient",
                   json={"patient_key": "walk-patient"}).json()["patient_id"]
    walk("POST", "/api/procedures/{procedure_id}/patient", f"/api/procedures/{made_id}/patient",
         json={"patient_key": "walk-patient"})
    walk("POST", "/api/patients/{patient_id}/links", f"/api/patients/{patient}/links",
         json={"earlier_id": pid, "later_id": made_id})
    with session_scope() as session:  # a scored pair to decide, whatever the walk's tiny videos gave the job
        row = session.exec(select(CrossLink).where(CrossLink.later_id == made_id)).first() or CrossLink(
            earlier_id=pid, later_id=made_id)
        row.result = {"pairs": [{"a": 1, "b": 2, "score": 0.4, "components": {}, "proposal": "review",
                                 "reason": "r", "views": None}]}
        session.add(row)
    walk("POST", "/api/patients/{patient_id}/decisions", f"/api/patients/{patient}/decisions",
         json={"earlier_id": pid, "later_id": made_id, "a": 1, "b": 2, "action": "confirm"})
    walk("DELETE", "/api/procedures/{procedure_id}/patient", f"/api/procedures/{made_id}/patient")

    track = min(client.get(f"/api/procedures/{pid}/tracks").json(), key=lambda t: t["first_frame"])
    tid, at = track["id"], track["first_frame"] + 4
    walk("POST", "/api/tracks/{track_id}/keyframes", f"/api/tracks/{tid}/keyframes",
         json={"frame": at, "box": blob_box(at)})
    walk("POST", "/api/tracks/{track_id}/accept", f"/api/tracks/{tid}/accept",
         json={"frame": at + 2})
    walk("DELETE", "/api/tracks/{track_id}/keyframes/{frame}", f"/api/tracks/{tid}/keyframes/{at + 2}")
    walk("POST", "/api/tracks/{track_id}/end", f"/api/tracks/{tid}/end", json={"frame": at + 4})
    walk("POST", "/api/tracks/{track_id}/undo", f"/api/tracks/{tid}/undo")
    split = walk("POST", "/api/tracks/{track_id}/split", f"/api/tracks/{tid}/split", json={"frame": at + 2}).json()
    walk("POST", "/api/tracks/{track_id}/join", f"/api/tracks/{tid}/join", json={"track_id": next(i for i in split["tracks"] if i != tid)})

    with session_scope() as session:  # a job still queued, as a busy worker would leave it
        queued = Job(procedure_id=pid, stage="local3d", status="queued", params={})
        session.add(queued)
        session.flush()
        job_id = queued.id
    walk("POST", "/api/jobs/{job_id}/cancel", f"/api/jobs/{job_id}/cancel")
    walk("POST", "/api/jobs/{job_id}/retry", f"/api/jobs/{job_id}/retry")
    walk("DELETE", "/api/procedures/{procedure_id}", f"/api/procedures/{made.json()['procedure']['id']}")

    email = me["email"]
    changed = walk("POST", "/api/me/password", "/api/me/password",
                   json={"current_password": PASSWORD, "new_password": "n3w-passw0rd"})
    client.headers["X-CSRF-Token"] = changed.json()["csrf_token"]
    walk("POST", "/api/logout", "/api/logout")
    back = walk("POST", "/api/login", "/api/login", json={"email": email, "password": "n3w-passw0rd"})
    del client.headers["X-CSRF-Token"]  # the page's form field, as a browser sends it
    walk("POST", "/logout", "/logout", data={"csrf_token": back.json()["csrf_token"]})
    page = client.get("/login").text
    form_token = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    walk("POST", "/login", "/login", data={"email": email, "password": "n3w-passw0rd", "csrf_token": form_token})

    assert walk.seen == _write_routes(app), f"write routes the walk does not cover: {_write_routes(app) - walk.seen}"


def test_any_physician_may_change_any_procedure_but_only_its_owner_or_an_admin_deletes_it(app, client, procedure):
    """The access model (README, Using it): records are shared by every physician; deletion is not."""
    pid = procedure["id"]
    with TestClient(app) as colleague, TestClient(app) as admin:
        login(colleague, new_user("physician"))
        login(admin, new_user("admin"))
        prompt = colleague.post(f"/api/procedures/{pid}/prompts", json={"frame": 5, "box": blob_box(5)})
        assert prompt.status_code == 201
        assert colleague.patch(f"/api/prompts/{prompt.json()['id']}", json={"label": "x"}).status_code == 200
        assert colleague.post(f"/api/procedures/{pid}/tracking", json={}).status_code == 202
        refused = colleague.delete(f"/api/procedures/{pid}")
        assert refused.status_code == 403 and "uploaded it" in refused.json()["detail"]
        assert admin.delete(f"/api/procedures/{pid}").status_code == 204
    with session_scope(write=False) as session:
        by = {e.action: e.user_id for e in session.exec(select(AuditEvent).where(
            AuditEvent.target_type == "procedure", AuditEvent.target_id == pid)).all()}
        assert session.exec(select(LesionPrompt).where(LesionPrompt.procedure_id == pid)).first() is None
    assert by["prompt_create"] != by["upload"] and by["delete"] not in (by["upload"], by["prompt_create"])


def test_an_account_made_on_the_command_line_names_the_os_account(monkeypatch, capsys):
    import getpass
    import io

    from app.cli import main

    email = f"cli-{new_user()}"
    monkeypatch.setattr("sys.stdin", io.StringIO(f"{PASSWORD}\n"))
    assert main(["createuser", email, "--role", "reviewer", "--password-stdin"]) == 0
    with session_scope(write=False) as session:
        event = session.exec(select(AuditEvent).where(AuditEvent.action == "user_create")
                             .order_by(AuditEvent.id.desc())).first()
    assert event.detail == {"email": email, "role": "reviewer", "via": "cli", "os_user": getpass.getuser()}
