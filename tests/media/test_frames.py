"""Server-decoded frames are the exact frames of the sequential decode, whatever order they are asked
in: forward steps (decoding on), jumps inside a GOP and across GOPs (keyframe seeks), going back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.media import frames as media
from app.pipeline.video import iter_frames
from tests.utils.videos import encode


def _video(path, frames=120, size=(96, 64), gop=10):
    rng = np.random.default_rng(0)

    def image(i):
        rgb = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8) // 4
        rgb[:, (i * 3) % size[0]] = 255
        return rgb

    # B-frames: decode order is not presentation order
    return encode(path, map(image, range(frames)), options={"g": str(gop), "bf": "2"})


@pytest.fixture
def video(tmp_path):
    path = _video(tmp_path / "v.mp4")
    yield path
    with media._readers_lock:  # each test opens its own file; do not keep decoders of deleted ones
        for reader in media._readers.values():
            reader.close()
        media._readers.clear()


def test_any_order_of_requests_gives_the_sequential_frames(video):
    truth = dict(iter_frames(video))
    order = [0, 1, 2, 3, 17, 18, 5, 119, 40, 41, 49, 50, 51, 48, 100, 3, 99, 118, 0]
    for i in order:
        assert np.array_equal(media.decode_frame(video, i), truth[i]), f"frame {i}"


def test_scaled_frames_and_jpegs_are_the_same_frames(video, tmp_path):
    small = dict(iter_frames(video, width=48))
    for i in [7, 8, 60, 2]:
        assert np.array_equal(media.decode_frame(video, i, width=48), small[i])
    truth = dict(iter_frames(video))
    jpeg, source = media.frame_jpeg(video, tmp_path / "cache", 33)
    assert source == "decoded"
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB).astype(int)
    assert np.abs(decoded - truth[33]).mean() < 6  # JPEG loss only: another frame differs by far more
    assert np.abs(decoded - truth[34]).mean() > np.abs(decoded - truth[33]).mean() + 1
    cached = tmp_path / "cache" / "w0" / "33.jpg"
    assert cached.read_bytes() == jpeg
    cached.write_bytes(b"the cached copy")
    assert media.frame_jpeg(video, tmp_path / "cache", 33) == (b"the cached copy", "cache")


def test_a_frame_past_the_end_is_an_index_error(video):
    with pytest.raises(IndexError):
        media.decode_frame(video, 120)
