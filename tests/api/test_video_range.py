"""The video the viewer plays: GET /api/procedures/{id}/video answers HTTP range requests (206 with
Content-Range, 416 for a range outside the file), needs a login, is gone with its procedure, and
audits an opening (no Range, or one from byte 0) but not the player's seeks."""

from __future__ import annotations

from sqlmodel import select

from tests.utils.users import login, new_user
from tests.utils.videos import write_video


def _upload(client, tmp_path):
    body = write_video(tmp_path / "v.mp4", frames=40, size=(64, 48)).read_bytes()
    response = client.post("/api/procedures", params={"filename": "v.mp4"}, content=body)
    assert response.status_code == 201, response.text
    return response.json()["procedure"]["id"], body


def _openings(pid):
    from app.core.db import session_scope
    from app.models import AuditEvent

    with session_scope() as session:
        return session.exec(select(AuditEvent).where(AuditEvent.action == "read_video",
                                                     AuditEvent.target_id == pid)).all()


def test_ranges_answer_206_with_the_bytes_asked_for(client, tmp_path):
    pid, body = _upload(client, tmp_path)
    whole = client.get(f"/api/procedures/{pid}/video")
    assert whole.status_code == 200 and whole.content == body
    assert whole.headers["accept-ranges"] == "bytes"
    assert whole.headers["content-type"] == "video/mp4"  # the browser's <video> is told what it gets
    part = client.get(f"/api/procedures/{pid}/video", headers={"Range": "bytes=100-199"})
    assert part.status_code == 206
    assert part.headers["content-range"] == f"bytes 100-199/{len(body)}"
    assert part.content == body[100:200]
    tail = client.get(f"/api/procedures/{pid}/video", headers={"Range": "bytes=-50"})
    assert tail.status_code == 206 and tail.content == body[-50:]
    open_ended = client.get(f"/api/procedures/{pid}/video", headers={"Range": f"bytes={len(body) - 10}-"})
    assert open_ended.status_code == 206 and open_ended.content == body[-10:]


def test_a_range_outside_the_file_is_416(client, tmp_path):
    pid, body = _upload(client, tmp_path)
    response = client.get(f"/api/procedures/{pid}/video", headers={"Range": f"bytes={len(body)}-"})
    assert response.status_code == 416
    assert response.headers["content-range"] == f"bytes */{len(body)}"
    assert client.get(f"/api/procedures/{pid}/video", headers={"Range": "bytes=x-y"}).status_code == 400


def test_only_an_opening_is_audited(client, tmp_path):
    pid, _ = _upload(client, tmp_path)
    assert client.get(f"/api/procedures/{pid}/video", headers={"Range": "bytes=0-"}).status_code == 206
    for start in (500, 1000, 2000):  # the player seeking
        assert client.get(f"/api/procedures/{pid}/video", headers={"Range": f"bytes={start}-"}).status_code == 206
    assert len(_openings(pid)) == 1


def test_the_video_needs_a_login_and_goes_with_its_procedure(client, anon, tmp_path):
    pid, _ = _upload(client, tmp_path)
    refused = anon.get(f"/api/procedures/{pid}/video", headers={"Range": "bytes=0-99"})
    assert refused.status_code == 401 and b"ftyp" not in refused.content  # no byte of the file
    # A read-only reviewer may watch it (reading is not limited to the uploader; deleting is).
    login(anon, new_user("reviewer"))
    assert anon.get(f"/api/procedures/{pid}/video", headers={"Range": "bytes=0-99"}).status_code == 206
    assert client.delete(f"/api/procedures/{pid}").status_code == 204
    for who in (client, anon):
        assert who.get(f"/api/procedures/{pid}/video", headers={"Range": "bytes=0-99"}).status_code == 404
    assert client.get(f"/api/procedures/{pid + 1000}/video").status_code == 404
