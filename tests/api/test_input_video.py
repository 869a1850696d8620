"""Videos that would fail later are refused at upload, or their stage failure says in words what is
wrong and where: a frame size outside the configured limits is a 422, a video damaged mid-file fails
its first full decode naming the frame, not with FFmpeg's `avcodec_send_packet()`."""

from __future__ import annotations

import pytest

from app.core.config import get_settings
from tests.utils.videos import damage, write_panning_video, write_video


def _videos(data_dir):
    return sorted((data_dir / "videos").glob("*")) if (data_dir / "videos").exists() else []


@pytest.mark.parametrize("size", [(16, 4096), (4096, 16), (16, 16)])
def test_a_frame_side_below_the_minimum_is_a_422_at_upload(client, tmp_path, data_dir, size):
    body = write_video(tmp_path / "thin.mp4", frames=3, size=size).read_bytes()
    before, videos = client.get("/api/procedures").json()["count"], _videos(data_dir)
    response = client.post("/api/procedures", params={"filename": "thin.mp4"}, content=body)
    assert response.status_code == 422, response.text
    assert f"the video is {size[0]}x{size[1]} pixels; each side must be between 32 and 4096" in response.text
    assert client.get("/api/procedures").json()["count"] == before and _videos(data_dir) == videos


def test_the_limits_are_settings_and_hold_for_resumable_uploads(app, client, video, no_upload_leftovers):
    """The 64x48 clip against a maximum of 60, through the resumable path."""
    app.dependency_overrides[get_settings] = lambda: get_settings().model_copy(update={"video_max_side": 60})
    upload = client.post("/api/uploads", json={"filename": "clip.mp4", "size": len(video)}).json()
    client.put(f"/api/uploads/{upload['id']}", content=video,
               headers={"Content-Range": f"bytes 0-{len(video) - 1}/{len(video)}"})
    response = client.post(f"/api/uploads/{upload['id']}/complete")
    assert response.status_code == 422 and "64x48 pixels; each side must be between 32 and 60" in response.text
    app.dependency_overrides.clear()
    assert client.post("/api/procedures", params={"filename": "clip.mp4"}, content=video).status_code == 201


def test_a_video_damaged_mid_file_fails_its_stage_naming_the_frame(client, tmp_path):
    good = write_panning_video(tmp_path / "pan.mp4", frames=80)
    body = damage(good, tmp_path / "damaged.mp4").read_bytes()
    response = client.post("/api/procedures", params={"filename": "damaged.mp4"}, content=body)
    assert response.status_code == 201, response.text  # its container and first frames read
    pid = response.json()["procedure"]["id"]
    jobs = {j["stage"]: j for j in client.get(f"/api/procedures/{pid}/jobs").json()["data"]}
    topology = jobs["topology"]
    assert topology["status"] == "failed"
    assert "avcodec" not in topology["error"] and "InvalidDataError" not in topology["error"]
    assert topology["error"].startswith("VideoError: the video is damaged near frame ")
    frame = int(topology["error"].split("near frame ")[1].split(":")[0])
    assert 0 < frame < 80 and "re-encode" in topology["error"]
