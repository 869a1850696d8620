"""A video's packet index is made once per file, and made again when the file changes."""

from __future__ import annotations

from app.pipeline import video
from app.pipeline.video import VideoFrames
from tests.utils.videos import write_video


def test_the_index_is_kept_per_file_and_follows_a_rewritten_file(tmp_path):
    path = write_video(tmp_path / "v.mp4", frames=12)
    video._packet_index.cache_clear()
    with VideoFrames(path) as a, VideoFrames(path) as b:
        assert a.frame_count == b.frame_count == 12
    assert video._packet_index.cache_info().hits == 1
    write_video(path, frames=20)
    with VideoFrames(path) as c:
        assert c.frame_count == 20 and c.read(19) is not None
