"""Exact decoded frames as JPEG for the browser, cached on disk per procedure and width.

Decoding seeks to the nearest keyframe (one open decoder per video, guarded by a lock, since a PyAV
container is not thread-safe), so a frame deep in a 45k-frame video costs a GOP, not the whole file."""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from app.pipeline.video import VideoFrames

JPEG_QUALITY = 88
_OPEN_MAX = 4
# Within this many frames ahead of the last one decoded, keep decoding instead of seeking back to a
# keyframe: playback and stepping forward then cost one frame each, not a GOP each.
READ_AHEAD = 90


class _Reader:
    """A decoder positioned in the video: a request just ahead of the position continues the decode."""

    def __init__(self, video: Path, width: int | None):
        self.video = VideoFrames(video, width=width)
        self.lock = threading.Lock()
        self._stream = None
        self._next = -1

    def read(self, index: int) -> np.ndarray | None:
        if self._stream is None or not self._next <= index < self._next + READ_AHEAD:
            self._stream = self.video.frames(index, self.video.frame_count)
        for i, rgb in self._stream:
            self._next = i + 1
            if i == index:
                return rgb
        self._stream = None
        return None

    def close(self) -> None:
        self.video.close()


_readers: OrderedDict[tuple[str, int | None], _Reader] = OrderedDict()
_readers_lock = threading.Lock()


def _reader(video: Path, width: int | None) -> _Reader:
    key = (str(video), width)
    with _readers_lock:
        if key in _readers:
            _readers.move_to_end(key)
            return _readers[key]
        reader = _readers[key] = _Reader(video, width)
        while len(_readers) > _OPEN_MAX:
            _, old = _readers.popitem(last=False)
            with old.lock:
                old.close()
        return reader


def decode_frame(video: Path, video_frame: int, width: int | None = None) -> np.ndarray:
    """One exact frame (RGB), at source size or scaled to `width`."""
    reader = _reader(video, width)
    with reader.lock:
        rgb = reader.read(video_frame)
    if rgb is None:
        raise IndexError(f"frame {video_frame} is beyond the end of the video")
    return rgb


def frame_jpeg(video: Path, cache_dir: Path, video_frame: int, width: int | None = None) -> Path:
    """Path of the cached JPEG of `video_frame` (decoded and written on first request)."""
    path = cache_dir / f"w{width or 0}" / f"{video_frame}.jpg"
    if path.is_file():
        return path
    rgb = decode_frame(video, video_frame, width)
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{threading.get_ident()}.part")  # concurrent requests for one frame
    tmp.write_bytes(data.tobytes())
    tmp.replace(path)
    return path
