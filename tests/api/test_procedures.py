"""Upload (streaming and resumable), validation by decoding, and what bad input leaves behind."""

from __future__ import annotations

import hashlib

import pytest

from app.core.config import get_settings
from tests.utils.videos import write_video


@pytest.fixture
def video(tmp_path):
    return write_video(tmp_path / "clip.mp4", frames=12)


def _leftovers(data_dir):
    return sorted(p.name for p in (data_dir / "uploads").glob("*")) if (data_dir / "uploads").exists() else []


def test_streaming_upload_runs_ingest(client, video, data_dir):
    body = video.read_bytes()
    response = client.post("/api/procedures", params={"filename": "clip.mp4", "name": "Case 1"}, content=body)
    assert response.status_code == 201, response.text
    procedure, job = response.json()["procedure"], response.json()["job"]
    assert procedure["sha256"] == hashlib.sha256(body).hexdigest()
    assert (procedure["width"], procedure["height"]) == (64, 48)
    # Immediate mode: the ingest job already ran.
    job = client.get(f"/api/jobs/{job['id']}").json()
    assert job["status"] == "done" and job["progress"] == 1.0
    procedure = client.get(f"/api/procedures/{procedure['id']}").json()
    assert procedure["status"] == "ready" and procedure["frame_count"] == 12 and procedure["fps"] == 25
    registry = client.get(f"/api/procedures/{procedure['id']}/registry").json()
    assert registry["count"] == 12 and registry["video_frames"][:3] == [0, 1, 2]
    assert registry["timestamps_s"][1] == pytest.approx(0.04)
    assert client.get(f"/api/procedures/{procedure['id']}/video").content == body
    assert procedure["id"] in [p["id"] for p in client.get("/api/procedures").json()["data"]]


@pytest.mark.parametrize("filename, body, status, words", [
    ("bad.mp4", b"\x00garbage" * 500, 422, "not a usable video"),
    ("empty.mp4", b"", 422, "empty"),
    ("notes.txt", b"hello", 422, "unsupported file type"),
])
def test_bad_upload_leaves_nothing(client, data_dir, filename, body, status, words):
    before = client.get("/api/procedures").json()["count"]
    videos_before = sorted((data_dir / "videos").glob("*")) if (data_dir / "videos").exists() else []
    response = client.post("/api/procedures", params={"filename": filename}, content=body)
    assert response.status_code == status and words in response.json()["detail"]
    assert str(data_dir) not in response.json()["detail"]
    assert client.get("/api/procedures").json()["count"] == before
    assert _leftovers(data_dir) == []
    assert (sorted((data_dir / "videos").glob("*")) if (data_dir / "videos").exists() else []) == videos_before


def test_size_cap_is_413(app, client, video, data_dir):
    small = get_settings().model_copy(update={"upload_max_bytes": 100})
    app.dependency_overrides[get_settings] = lambda: small
    response = client.post("/api/procedures", params={"filename": "clip.mp4"}, content=video.read_bytes())
    assert response.status_code == 413
    assert client.post("/api/uploads", json={"filename": "clip.mp4", "size": 101}).status_code == 413
    assert _leftovers(data_dir) == []


def test_resumable_upload_survives_a_dropped_chunk(client, video):
    body = video.read_bytes()
    upload = client.post("/api/uploads", json={"filename": "clip.mp4", "size": len(body), "name": "R"}).json()
    half = len(body) // 2
    put = client.put(f"/api/uploads/{upload['id']}", content=body[:half],
                     headers={"Content-Range": f"bytes 0-{half - 1}/{len(body)}"})
    assert put.json()["offset"] == half
    # The client lost the reply and re-sends from 0: refused with the offset to resume from.
    again = client.put(f"/api/uploads/{upload['id']}", content=body[:half],
                       headers={"Content-Range": f"bytes 0-{half - 1}/{len(body)}"})
    assert again.status_code == 409
    offset = client.get(f"/api/uploads/{upload['id']}").json()["offset"]
    assert offset == half
    early = client.post(f"/api/uploads/{upload['id']}/complete")
    assert early.status_code == 409 and "incomplete" in early.json()["detail"]
    client.put(f"/api/uploads/{upload['id']}", content=body[offset:],
               headers={"Content-Range": f"bytes {offset}-{len(body) - 1}/{len(body)}"})
    done = client.post(f"/api/uploads/{upload['id']}/complete")
    assert done.status_code == 201, done.text
    assert done.json()["procedure"]["sha256"] == hashlib.sha256(body).hexdigest()
    assert done.json()["procedure"]["name"] == "R"
    assert client.get(f"/api/uploads/{upload['id']}").status_code == 404


def test_unknown_upload_and_procedure_are_404(client):
    assert client.get("/api/uploads/" + "0" * 24).status_code == 404
    assert client.get("/api/uploads/../../etc").status_code == 404
    assert client.get("/api/procedures/999999").status_code == 404


def test_delete_procedure_removes_video(client, tmp_path, data_dir):
    video = write_video(tmp_path / "unique.mp4", frames=17)  # bytes no other test uploads
    created = client.post("/api/procedures", params={"filename": "clip.mp4"}, content=video.read_bytes()).json()
    path = data_dir / "videos" / f"{created['procedure']['sha256']}.mp4"
    twin = client.post("/api/procedures", params={"filename": "clip.mp4"}, content=video.read_bytes()).json()
    assert client.delete(f"/api/procedures/{created['procedure']['id']}").status_code == 204
    assert path.exists()  # still used by the twin upload of the same file
    assert client.delete(f"/api/procedures/{twin['procedure']['id']}").status_code == 204
    assert not path.exists()
    assert client.get(f"/api/procedures/{created['procedure']['id']}").status_code == 404
