"""Resumable uploads: abandoned ones expire, a user's open ones are capped, Content-Range's
END and TOTAL are checked as well as START, and validating a video never runs on the event loop."""

from __future__ import annotations

import asyncio
import os
import time

import pytest

from app.core.config import get_settings
from tests.utils.users import login, new_user

pytestmark = pytest.mark.usefixtures("no_upload_leftovers")


def _create(client, size: int) -> str:
    response = client.post("/api/uploads", json={"filename": "clip.mp4", "size": size})
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _age(data_dir, upload_id: str, hours: float) -> None:
    then = time.time() - hours * 3600
    for suffix in (".part", ".json"):
        os.utime(data_dir / "uploads" / f"{upload_id}{suffix}", (then, then))


def test_an_upload_untouched_for_a_day_expires(client, data_dir, video):
    stale, fresh = _create(client, len(video)), _create(client, len(video))
    _age(data_dir, stale, 25)
    _age(data_dir, fresh, 23)
    orphan = data_dir / "uploads" / "0123456789abcdef01234567.part"  # a streamed upload cut off by a crash
    orphan.write_bytes(b"x" * 10)
    os.utime(orphan, (time.time() - 30 * 3600,) * 2)
    gone = client.get(f"/api/uploads/{stale}")
    assert gone.status_code == 404 and "expire after 24 hours" in gone.json()["detail"]
    assert not (data_dir / "uploads" / f"{stale}.part").exists() and not orphan.exists()
    assert client.get(f"/api/uploads/{fresh}").status_code == 200


def test_a_user_holds_a_bounded_number_of_open_uploads(client, app, data_dir, video):
    cap = get_settings().uploads_per_user_max
    ids = [_create(client, len(video)) for _ in range(cap)]
    refused = client.post("/api/uploads", json={"filename": "clip.mp4", "size": len(video)})
    assert refused.status_code == 409 and "DELETE /api/uploads/ID" in refused.json()["detail"]
    from fastapi.testclient import TestClient

    with TestClient(app) as other:  # the cap is per user
        login(other, new_user())
        assert other.post("/api/uploads", json={"filename": "clip.mp4", "size": len(video)}).status_code == 201
    assert client.delete(f"/api/uploads/{ids[0]}").status_code == 204
    _create(client, len(video))
    _age(data_dir, ids[1], 25)  # an expired one no longer counts
    _create(client, len(video))


@pytest.mark.parametrize("header, status, words", [
    (None, 400, "Content-Range: bytes START-END/TOTAL is required"),
    ("bytes 0-9", 400, "START-END/TOTAL"),
    ("bytes 0-9/*", 400, "START-END/TOTAL"),
    ("bytes 9-0/{size}", 400, "before its start"),
    ("bytes 0-9/{bigger}", 400, "is not the upload's size"),
    ("bytes 0-{size}/{size}", 416, "past the last byte"),
    ("bytes 0-{big}/{size}", 416, "past the last byte"),
])
def test_content_range_is_checked_whole(client, video, header, status, words):
    upload = _create(client, len(video))
    headers = {} if header is None else {
        "content-range": header.format(size=len(video), bigger=len(video) + 1, big="9" * 19)}
    response = client.put(f"/api/uploads/{upload}", content=video[:10], headers=headers)
    assert response.status_code == status, response.text
    assert words in response.json()["detail"]
    assert client.get(f"/api/uploads/{upload}").json()["offset"] == 0


@pytest.mark.parametrize("sent", [9, 11])
def test_a_body_that_is_not_the_declared_range_stores_nothing(client, video, sent):
    upload = _create(client, len(video))
    response = client.put(f"/api/uploads/{upload}", content=video[:sent],
                          headers={"content-range": f"bytes 0-9/{len(video)}"})
    assert response.status_code == 400 and "Content-Range" in response.json()["detail"]
    assert client.get(f"/api/uploads/{upload}").json()["offset"] == 0
    ok = client.put(f"/api/uploads/{upload}", content=video[:10], headers={"content-range": f"bytes 0-9/{len(video)}"})
    assert ok.status_code == 200 and ok.json()["offset"] == 10


def _on_event_loop() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


def test_validation_and_hashing_run_off_the_event_loop(client, video, monkeypatch):
    import hashlib

    from app.services import uploads

    seen: dict[str, list[bool]] = {"probe": [], "hash": []}
    probe, sha256 = uploads.check_decodable, hashlib.sha256

    def watched_probe(path):
        seen["probe"].append(_on_event_loop())
        return probe(path)

    class WatchedSha256:
        def __init__(self, *args):
            self._h = sha256(*args)

        def update(self, data):
            seen["hash"].append(_on_event_loop())
            self._h.update(data)

        def hexdigest(self):
            return self._h.hexdigest()

    monkeypatch.setattr(uploads, "check_decodable", watched_probe)
    monkeypatch.setattr(uploads.hashlib, "sha256", WatchedSha256)
    response = client.post("/api/procedures", params={"filename": "clip.mp4"}, content=video)
    assert response.status_code == 201, response.text
    assert response.json()["procedure"]["sha256"] == sha256(video).hexdigest()
    assert seen["probe"] == [False] and seen["hash"] and not any(seen["hash"])
