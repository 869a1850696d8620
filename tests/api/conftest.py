"""Fixtures shared by the API tests."""

from __future__ import annotations

import pytest

from tests.utils.videos import blob_box, write_blob_video, write_panning_video, write_video


@pytest.fixture
def procedure(client, tmp_path):
    """A 30-frame procedure with a moving blob, uploaded and ingested (modules may override it)."""
    video = write_blob_video(tmp_path / "blob.mp4", frames=30)
    response = client.post("/api/procedures", params={"filename": "blob.mp4"}, content=video.read_bytes())
    assert response.status_code == 201
    return response.json()["procedure"]


@pytest.fixture
def panning_procedure(client, tmp_path):
    video = write_panning_video(tmp_path / "pan.mp4", frames=80)
    response = client.post("/api/procedures", params={"filename": "pan.mp4"}, content=video.read_bytes())
    assert response.status_code == 201, response.text
    return response.json()["procedure"]


@pytest.fixture
def seen_twice(client, tmp_path):
    """A lesion seen twice: two tracks and their identity stage, done."""
    video = write_blob_video(tmp_path / "twice.mp4", frames=36, hidden=range(14, 22))
    pid = client.post("/api/procedures", params={"filename": "twice.mp4"}, content=video.read_bytes()
                      ).json()["procedure"]["id"]
    for frame in (6, 28):
        assert client.post(f"/api/procedures/{pid}/prompts", json={"frame": frame, "box": blob_box(frame)}
                           ).status_code == 201
    job = client.post(f"/api/procedures/{pid}/tracking", json={}).json()
    assert job["status"] == "done", job["error"]
    jobs = {j["stage"]: j for j in client.get(f"/api/procedures/{pid}/jobs").json()["data"]}
    assert jobs["identity"]["status"] == "done", jobs["identity"]["error"]
    return pid


@pytest.fixture
def video(tmp_path):
    """A 12-frame clip's bytes, for the upload tests (modules may override it)."""
    return write_video(tmp_path / "clip.mp4", frames=12).read_bytes()


@pytest.fixture
def no_upload_leftovers(data_dir):
    """Uploads a test left open would count as leftovers in other tests sharing the data directory."""
    root = data_dir / "uploads"
    before = set(root.iterdir()) if root.exists() else set()
    yield
    for path in set(root.iterdir()) - before if root.exists() else ():
        path.unlink(missing_ok=True)
