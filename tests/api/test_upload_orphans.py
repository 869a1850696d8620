"""A video whose registration fails leaves no file that no row owns: the row is written before the file
moves under videos/, and a commit that fails after the move takes the file back unless another
procedure holds the same bytes (videos are stored once per content). Faults are injected into the
upload's own database session, on SQLite and PostgreSQL alike."""

from __future__ import annotations

import hashlib

import pytest
from sqlalchemy import event
from sqlalchemy.orm import Session

from app.models import Procedure
from tests.utils.videos import write_video


class Refused(RuntimeError):
    pass


@pytest.fixture
def refuse():
    """refuse(hook, name): the session's `hook` (before_flush, before_commit) raises while it holds a
    procedure called `name`."""
    added = []

    def install(hook: str, name: str) -> None:
        def check(session, *args) -> None:
            held = list(session.new) + list(session.identity_map.values())
            if any(isinstance(o, Procedure) and o.name == name for o in held):
                raise Refused(f"{hook} refused {name}")
        event.listen(Session, hook, check)
        added.append((hook, check))

    yield install
    for hook, check in added:
        event.remove(Session, hook, check)


def _unique_video(tmp_path, frames: int) -> tuple[bytes, str]:
    body = write_video(tmp_path / f"v{frames}.mp4", frames=frames, size=(96, 64)).read_bytes()
    return body, hashlib.sha256(body).hexdigest()


def _staged(data_dir) -> set:
    return set((data_dir / "uploads").glob("*.part")) if (data_dir / "uploads").exists() else set()


def _left(data_dir, sha: str, staged_before: set) -> list:
    return sorted((data_dir / "videos").glob(f"{sha}.*")) + sorted(_staged(data_dir) - staged_before)


@pytest.mark.parametrize("hook", ["before_flush", "before_commit"])
def test_a_failed_registration_leaves_no_video(client, tmp_path, data_dir, refuse, hook, no_upload_leftovers):
    body, sha = _unique_video(tmp_path, frames=17 if hook == "before_flush" else 19)
    refuse(hook, "refused")
    before = _staged(data_dir)
    with pytest.raises(Refused):
        client.post("/api/procedures", params={"filename": "clip.mp4", "name": "refused"}, content=body)
    assert _left(data_dir, sha, before) == []


def test_a_failed_resumable_completion_leaves_no_video(client, tmp_path, data_dir, refuse, no_upload_leftovers):
    body, sha = _unique_video(tmp_path, frames=21)
    upload = client.post("/api/uploads", json={"filename": "clip.mp4", "size": len(body), "name": "refused"}).json()
    client.put(f"/api/uploads/{upload['id']}", content=body,
               headers={"Content-Range": f"bytes 0-{len(body) - 1}/{len(body)}"})
    refuse("before_commit", "refused")
    before = _staged(data_dir) - {data_dir / "uploads" / f"{upload['id']}.part"}
    with pytest.raises(Refused):
        client.post(f"/api/uploads/{upload['id']}/complete")
    assert _left(data_dir, sha, before) == []


def test_a_failed_registration_keeps_the_file_another_procedure_holds(client, tmp_path, data_dir, refuse):
    body, sha = _unique_video(tmp_path, frames=23)
    first = client.post("/api/procedures", params={"filename": "clip.mp4", "name": "first"}, content=body)
    assert first.status_code == 201
    refuse("before_commit", "second")
    before = _staged(data_dir)
    with pytest.raises(Refused):
        client.post("/api/procedures", params={"filename": "clip.mp4", "name": "second"}, content=body)
    [kept] = _left(data_dir, sha, before)
    assert hashlib.sha256(kept.read_bytes()).hexdigest() == sha
    assert client.get(f"/api/procedures/{first.json()['procedure']['id']}/video").status_code == 200
