"""Identity that is never reused, deletion as a physician expects (owner or admin, files removed,
decision log archived), and the audit of deletes, exports and video reads."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlmodel import select

from app.core.config import get_settings
from app.core.db import session_scope
from app.models import AuditEvent, Decision, Procedure
from app.services.artifacts import artifacts_of
from tests.utils.users import login, new_user
from tests.utils.videos import write_video


def _upload(client, path) -> dict:
    response = client.post("/api/procedures", params={"filename": "clip.mp4"}, content=path.read_bytes())
    assert response.status_code == 201, response.text
    return response.json()["procedure"]


def _procedure(pid: int) -> Procedure:
    with session_scope(write=False) as session:
        return session.get(Procedure, pid)


def _audit(action: str, pid: int) -> list[AuditEvent]:
    with session_scope(write=False) as session:
        return list(session.exec(select(AuditEvent).where(AuditEvent.action == action,
                                                          AuditEvent.target_id == pid)).all())


def test_a_new_procedure_never_shows_a_deleted_ones_frames(client, tmp_path):
    first = _upload(client, write_video(tmp_path / "a.mp4", frames=9, size=(80, 48)))
    frame_a = client.get(f"/api/procedures/{first['id']}/frames/0.jpg")
    assert frame_a.status_code == 200
    folder = artifacts_of(get_settings(), _procedure(first["id"]))
    assert (folder / "frames").is_dir()
    assert client.delete(f"/api/procedures/{first['id']}").status_code == 204
    assert not folder.exists()

    second = _upload(client, write_video(tmp_path / "b.mp4", frames=11, size=(96, 64)))
    assert second["id"] > first["id"]  # SQLite without AUTOINCREMENT handed the deleted id out again
    frame_b = client.get(f"/api/procedures/{second['id']}/frames/0.jpg")
    assert frame_b.status_code == 200 and frame_b.content != frame_a.content
    assert client.get(f"/api/procedures/{first['id']}/frames/0.jpg").status_code == 404


def test_only_the_owner_or_an_admin_deletes(app, client, tmp_path):
    mine = _upload(client, write_video(tmp_path / "o.mp4", frames=8, size=(64, 32)))
    with TestClient(app) as other:
        login(other, new_user("physician"))
        refused = other.delete(f"/api/procedures/{mine['id']}")
        assert refused.status_code == 403 and "admin" in refused.json()["detail"]
    assert client.get(f"/api/procedures/{mine['id']}").status_code == 200
    with TestClient(app) as admin:
        login(admin, new_user("admin"))
        assert admin.delete(f"/api/procedures/{mine['id']}").status_code == 204
    assert client.get(f"/api/procedures/{mine['id']}").status_code == 404
    assert mine["id"] not in [p["id"] for p in client.get("/api/procedures").json()["data"]]


def test_delete_keeps_the_decision_log_and_is_audited(app, client, tmp_path):
    procedure = _upload(client, write_video(tmp_path / "d.mp4", frames=10, size=(64, 40)))
    me = client.get("/api/me").json()["user"]["id"]
    with session_scope() as session:
        session.add(Decision(procedure_id=procedure["id"], a=1, b=2, a_key="1:-:0-3", b_key="2:-:5-9",
                             action="confirm", user_id=me, note="same polyp"))
    assert client.delete(f"/api/procedures/{procedure['id']}").status_code == 204
    tomb = _procedure(procedure["id"])
    assert tomb.deleted_at is not None and tomb.deleted_by == me
    [event] = _audit("delete", procedure["id"])
    assert event.user_id == me and event.at is not None

    assert client.get(f"/api/archive/procedures/{procedure['id']}").status_code == 403  # admins only
    with TestClient(app) as admin:
        login(admin, new_user("admin"))
        archive = admin.get(f"/api/archive/procedures/{procedure['id']}")
        assert archive.status_code == 200, archive.text
        body = archive.json()
        assert body["procedure"]["deleted_by"] == me
        assert [d["note"] for d in body["decisions"]] == ["same polyp"]
        listed = admin.get("/api/archive/procedures").json()
        assert procedure["id"] in [p["id"] for p in listed]
        trail = admin.get("/api/audit", params={"target_type": "procedure", "target_id": procedure["id"]}).json()
        assert {"upload", "delete"} <= {e["action"] for e in trail}


def test_video_reads_and_exports_are_audited(client, tmp_path):
    procedure = _upload(client, write_video(tmp_path / "v.mp4", frames=8, size=(48, 32)))
    assert client.get(f"/api/procedures/{procedure['id']}/video").status_code == 200
    assert client.get(f"/api/procedures/{procedure['id']}/video", headers={"Range": "bytes=100-"}).status_code == 206
    assert client.get(f"/api/procedures/{procedure['id']}/record").status_code == 200
    assert len(_audit("read_video", procedure["id"])) == 1  # the seek is not another opening
    [export] = _audit("export_record", procedure["id"])
    assert export.user_id == client.get("/api/me").json()["user"]["id"]


def test_a_reviewer_cannot_read_the_archive_or_audit(app):
    with TestClient(app) as reviewer:
        login(reviewer, new_user("reviewer"))
        assert reviewer.get("/api/audit").status_code == 403
        assert reviewer.get("/api/archive/procedures").status_code == 403


def test_ids_and_offsets_past_int64_are_422_not_500(client):
    huge = 2**63
    for url in (f"/api/procedures/{huge}", f"/api/tracks/{huge}", f"/api/tracks/{huge}/local3d",
                f"/api/tracks/1/masks/{huge}.png", f"/api/archive/procedures/{huge}"):
        assert client.get(url).status_code in (403, 422), url
    assert client.get("/api/procedures", params={"offset": huge}).status_code == 422
    assert client.post("/api/procedures/1/tracking", json={"prompt_ids": [huge]}).status_code in (404, 422)


def test_rows_a_stage_writes_during_the_delete_are_not_served(client, tmp_path):
    from app.models import Track

    response = client.post("/api/procedures", params={"filename": "r.mp4"},
                           content=write_video(tmp_path / "r.mp4", frames=8, size=(64, 48)).read_bytes())
    procedure, job = response.json()["procedure"], response.json()["job"]
    prompt = client.post(f"/api/procedures/{procedure['id']}/prompts", json={"frame": 1, "box": [2, 2, 20, 20]}).json()
    assert client.delete(f"/api/procedures/{procedure['id']}").status_code == 204
    assert client.get(f"/api/jobs/{job['id']}").status_code == 404
    assert client.post(f"/api/jobs/{job['id']}/retry").status_code == 404
    assert client.get(f"/api/prompts/{prompt['id']}").status_code == 404
    with session_scope() as session:  # a tracking job that finished writing after the delete
        track = Track(procedure_id=procedure["id"], source_width=64, source_height=48, work_width=64,
                      work_height=48, engine_name="e", engine_version="1", tracked_frames=1)
        session.add(track)
        session.flush()
        tid = track.id
    for url in (f"/api/tracks/{tid}", f"/api/tracks/{tid}/masks/0.png", f"/api/tracks/{tid}/outline/0.jpg"):
        response = client.get(url)
        assert response.status_code == 404 and "deleted" in response.json()["detail"], url
