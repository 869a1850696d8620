"""Cancelling a resumable upload (DELETE /api/uploads/ID, the upload page's Cancel): only its owner may,
the bytes the server held are gone, and a chunk or a completion that arrives after it (or meets it
half-way) finds no upload instead of bringing the file back or registering a procedure."""

from __future__ import annotations

import asyncio
import os

import pytest
from fastapi.testclient import TestClient

from app.core.config import get_settings
from app.services.uploads import ResumableUploads, UploadError
from tests.utils.users import login, new_user

pytestmark = pytest.mark.usefixtures("no_upload_leftovers")


def _files(data_dir, upload_id: str) -> list[str]:
    return sorted(p.name for p in (data_dir / "uploads").glob(f"{upload_id}.*"))


def _started(client, video: bytes, sent: int) -> str:
    upload = client.post("/api/uploads", json={"filename": "clip.mp4", "size": len(video)}).json()["id"]
    put = client.put(f"/api/uploads/{upload}", content=video[:sent],
                     headers={"content-range": f"bytes 0-{sent - 1}/{len(video)}"})
    assert put.status_code == 200 and put.json()["offset"] == sent
    return upload


def _procedure_count(client) -> int:
    return client.get("/api/procedures").json()["count"]


def test_cancelling_your_upload_deletes_what_the_server_held(client, data_dir, video):
    procedures = _procedure_count(client)
    upload = _started(client, video, 100)
    assert _files(data_dir, upload) == [f"{upload}.json", f"{upload}.part"]
    assert client.delete(f"/api/uploads/{upload}").status_code == 204
    assert _files(data_dir, upload) == []
    gone = client.get(f"/api/uploads/{upload}")
    assert gone.status_code == 404 and "cancelled" in gone.json()["detail"]
    # What a chunk or a completion still on its way meets afterwards: nothing to write to or register.
    late = client.put(f"/api/uploads/{upload}", content=video[100:200],
                      headers={"content-range": f"bytes 100-199/{len(video)}"})
    assert late.status_code == 404
    assert client.post(f"/api/uploads/{upload}/complete").status_code == 404
    assert _files(data_dir, upload) == [] and _procedure_count(client) == procedures
    assert client.delete(f"/api/uploads/{upload}").status_code == 404  # twice: already gone


def test_another_users_upload_is_not_found_and_stays(client, app, data_dir, video):
    upload = _started(client, video, 100)
    with TestClient(app) as other:
        login(other, new_user())
        refused = other.delete(f"/api/uploads/{upload}")
        assert refused.status_code == 404 and refused.json()["detail"] == "no such upload"
    assert client.get(f"/api/uploads/{upload}").json()["offset"] == 100
    assert _files(data_dir, upload) == [f"{upload}.json", f"{upload}.part"]


def test_a_reviewer_may_not_cancel_uploads(client, app, video):
    upload = _started(client, video, 100)
    with TestClient(app) as reviewer:
        login(reviewer, new_user("reviewer"))
        assert reviewer.delete(f"/api/uploads/{upload}").status_code == 403
    assert client.get(f"/api/uploads/{upload}").status_code == 200


@pytest.mark.parametrize("upload_id", ["0123456789abcdef01234567", "not-an-id", "9" * 200])
def test_an_unknown_upload_is_not_found(client, upload_id):
    response = client.delete(f"/api/uploads/{upload_id}")
    assert response.status_code == 404 and "no such upload" in response.json()["detail"]


def test_a_finished_upload_cannot_be_cancelled(client, data_dir, video):
    """Completed, it is a procedure: DELETE /api/uploads/ID does not touch it (the procedure's own
    DELETE does)."""
    upload = _started(client, video, len(video))
    done = client.post(f"/api/uploads/{upload}/complete")
    assert done.status_code == 201, done.text
    procedure = done.json()["procedure"]
    response = client.delete(f"/api/uploads/{upload}")
    assert response.status_code == 404
    assert client.get(f"/api/procedures/{procedure['id']}").json()["status"] != "failed"
    assert any((data_dir / "videos").glob(f"{procedure['sha256']}.*"))
    assert client.get(f"/api/procedures/{procedure['id']}/video").status_code == 200


def test_a_cancel_during_a_chunk_leaves_no_file(client, data_dir, video):
    """The page aborts its chunk and sends DELETE at once: the server may still be writing that chunk.
    The writer goes on into the deleted file, and nothing is left when it ends."""
    upload = client.post("/api/uploads", json={"filename": "clip.mp4", "size": len(video)}).json()
    user_id = client.get("/api/me").json()["user"]["id"]
    uploads = ResumableUploads(get_settings())
    pending = uploads.get(upload["id"], user_id)

    async def chunks():
        yield video[:50]
        uploads.discard(uploads.get(upload["id"], user_id))  # the DELETE, between two pieces of the body
        yield video[50:100]

    assert asyncio.run(uploads.append(pending, 0, 99, chunks())) == 100
    assert _files(data_dir, upload["id"]) == []
    with pytest.raises(UploadError) as late:  # the next chunk
        uploads.get(upload["id"], user_id)
    assert late.value.status == 404


def test_a_cancel_while_completing_registers_nothing(client, data_dir, video, monkeypatch):
    """DELETE lands while the completion hashes the file: the completion answers 404 and leaves no
    procedure and no file."""
    from app.services import uploads as service

    upload = _started(client, video, len(video))
    user_id = client.get("/api/me").json()["user"]["id"]
    uploads = ResumableUploads(get_settings())
    hash_file = service.sha256_of

    def hash_then_cancel(path):
        digest = hash_file(path)
        uploads.discard(uploads.get(upload, user_id))
        return digest

    monkeypatch.setattr(service, "sha256_of", hash_then_cancel)
    procedures = _procedure_count(client)
    response = client.post(f"/api/uploads/{upload}/complete")
    assert response.status_code == 404, response.text
    assert _procedure_count(client) == procedures and _files(data_dir, upload) == []


def test_a_chunk_whose_sender_went_away_keeps_what_was_written(client, app, data_dir):
    """The page's Cancel aborts its chunk mid-body: the server answers (not an unhandled exception in
    its log) and keeps what it had written (whole megabytes), from which a dropped connection resumes."""
    video = os.urandom(3 << 20)  # never completed: it need not decode
    upload = client.post("/api/uploads", json={"filename": "clip.mp4", "size": len(video)}).json()["id"]
    headers = [(k.lower().encode(), v.encode()) for k, v in client.headers.items()]
    headers += [(b"cookie", "; ".join(f"{k}={v}" for k, v in client.cookies.items()).encode()),
                (b"content-range", f"bytes 0-{(2 << 20) - 1}/{len(video)}".encode()),
                (b"content-length", str(2 << 20).encode())]
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "PUT",
             "scheme": "http", "path": f"/api/uploads/{upload}", "raw_path": f"/api/uploads/{upload}".encode(),
             "query_string": b"", "headers": headers, "client": ("127.0.0.1", 5000), "server": ("testserver", 80),
             "root_path": ""}
    body = video[:(3 << 20) // 2]
    incoming = [{"type": "http.request", "body": body[i:i + 65536], "more_body": True}
                for i in range(0, len(body), 65536)] + [{"type": "http.disconnect"}]
    sent = []

    async def receive():
        return incoming.pop(0) if incoming else {"type": "http.disconnect"}

    async def send(message):
        sent.append(message)

    asyncio.run(app(scope, receive, send))
    assert sent[0]["type"] == "http.response.start" and sent[0]["status"] == 400
    assert b"connection closed" in b"".join(m.get("body", b"") for m in sent[1:])
    assert client.get(f"/api/uploads/{upload}").json()["offset"] == 1 << 20
    assert (data_dir / "uploads" / f"{upload}.part").read_bytes() == video[:1 << 20]
