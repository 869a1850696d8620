"""Every decoder over a video damaged mid-file fails with the same words: where it broke (a frame past
the last one that decoded) and what to do, never FFmpeg's raw `avcodec_send_packet()`."""

from __future__ import annotations

import re

import pytest

from app.pipeline.video import VideoError, VideoFrames, iter_decoded, iter_frames
from tests.utils.videos import damage, write_panning_video


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    root = tmp_path_factory.mktemp("damaged")
    return damage(write_panning_video(root / "pan.mp4", frames=80), root / "damaged.mp4")


def _frame_named(message: str) -> int:
    match = re.fullmatch(r"the video is damaged near frame (\d+): its data there cannot be decoded \(.+\); "
                         r"re-export or re-encode the video and upload it again", message)
    assert match, message
    return int(match.group(1))


@pytest.mark.parametrize("decode", [
    lambda path: [i for i, _ in iter_frames(path)],
    lambda path: [f.index for f in iter_decoded(path)],
    lambda path: [f.index for f in iter_decoded(path, stride=2)],
    lambda path: [i for i, _ in VideoFrames(path).frames(0, 80)],
    lambda path: [i for i, _ in VideoFrames(path).pick(range(80))],
], ids=["iter_frames", "iter_decoded", "iter_decoded_stride2", "frames", "pick"])
def test_a_damaged_video_names_the_frame_where_decoding_broke(damaged, decode):
    with pytest.raises(VideoError) as err:
        decode(damaged)
    assert 0 < _frame_named(str(err.value)) < 80
