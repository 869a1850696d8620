"""Fixtures shared by the API tests."""

from __future__ import annotations

import pytest

from tests.utils.videos import write_blob_video


@pytest.fixture
def procedure(client, tmp_path):
    """A 30-frame procedure with a moving blob, uploaded and ingested (modules may override it)."""
    video = write_blob_video(tmp_path / "blob.mp4", frames=30)
    response = client.post("/api/procedures", params={"filename": "blob.mp4"}, content=video.read_bytes())
    assert response.status_code == 201
    return response.json()["procedure"]
