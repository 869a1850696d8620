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
_readers: OrderedDict[tuple[str, int | None], tuple[VideoFrames, threading.Lock]] = OrderedDict()
_readers_lock = threading.Lock()


def _reader(video: Path, width: int | None) -> tuple[VideoFrames, threading.Lock]:
    key = (str(video), width)
    with _readers_lock:
        if key in _readers:
            _readers.move_to_end(key)
            return _readers[key]
        entry = (VideoFrames(video, width=width), threading.Lock())
        _readers[key] = entry
        while len(_readers) > _OPEN_MAX:
            _, (old, old_lock) = _readers.popitem(last=False)
            with old_lock:
                old.close()
        return entry


def decode_frame(video: Path, video_frame: int, width: int | None = None) -> np.ndarray:
    """One exact frame (RGB), at source size or scaled to `width`."""
    reader, lock = _reader(video, width)
    with lock:
        frames = list(reader.frames(video_frame, video_frame + 1))
    if not frames:
        raise IndexError(f"frame {video_frame} is beyond the end of the video")
    return frames[0][1]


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
