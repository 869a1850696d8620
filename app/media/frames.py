"""Exact decoded frames for the browser (JPEG: from the frame pack Layer 1 writes, else decoded and
cached on disk per procedure and width), the track outlines and the record's images.

The viewer plays the video itself with the browser's decoder where it can (GET .../video); these frames
serve the rest: the first frame before the video is ready, codecs the browser cannot play, evidence
images. One open decoder per video and width, guarded by a lock (a PyAV container is not thread-safe).
A request costs the frames decoded since the nearest earlier keyframe, or since the decoder's position
when that is nearer (stepping and playback: one frame each); only the frame asked for is converted out
of YUV, straight to the layout its user needs."""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path
from typing import NamedTuple

import av
import numpy as np

from app.media.frame_pack import pack_folder, packed_frame
from app.media.jpeg import bgr_jpeg, planes_jpeg
from app.pipeline.video import VideoError, VideoFrames, YuvPlanes

_OPEN_MAX = 4


class _Reader:
    """An open decoder of one video at one width, and the lock its users take turns with."""

    def __init__(self, video: Path, width: int | None) -> None:
        self.frames, self.lock = VideoFrames(video, width), threading.Lock()

    def close(self) -> None:
        self.frames.close()


_readers: OrderedDict[tuple[str, int | None], _Reader] = OrderedDict()
_readers_lock = threading.Lock()


def _reader(video: Path, width: int | None) -> _Reader:
    key = (str(video), width)
    with _readers_lock:
        if key in _readers:
            _readers.move_to_end(key)
            return _readers[key]
        try:
            reader = _readers[key] = _Reader(video, width)
        except (av.error.InvalidDataError, av.error.FFmpegError, OSError, IndexError) as exc:
            raise VideoError(f"not a readable video file ({exc.__class__.__name__})") from exc
        while len(_readers) > _OPEN_MAX:
            _, old = _readers.popitem(last=False)
            with old.lock:
                old.close()
        return reader


def _decode(video: Path, video_frame: int, width: int | None, fmt: str) -> np.ndarray | YuvPlanes:
    reader = _reader(video, width)
    with reader.lock:
        image = reader.frames.read_planes(video_frame) if fmt == "yuv420p" else reader.frames.read(video_frame, fmt)
    if image is None:
        raise IndexError(f"frame {video_frame} is beyond the end of the video")
    return image


def decode_frame(video: Path, video_frame: int, width: int | None = None) -> np.ndarray:
    """One exact frame (RGB), at source size or scaled to `width`."""
    return _decode(video, video_frame, width, "rgb24")


class FrameJpeg(NamedTuple):
    data: bytes
    source: str  # "pack", "cache" (decoded by an earlier request) or "decoded"


def frame_jpeg(video: Path, cache_dir: Path, video_frame: int, width: int | None = None, stride: int = 1) -> FrameJpeg:
    """The JPEG of `video_frame`: from the frame pack (every registry frame at source size, written by
    Layer 1; `stride` is the registry's), else from the per-width cache, else decoded and cached."""
    if width is None and (packed := packed_frame(pack_folder(cache_dir), video_frame, stride)) is not None:
        return FrameJpeg(packed, "pack")
    path = cache_dir / f"w{width or 0}" / f"{video_frame}.jpg"
    if path.is_file():
        return FrameJpeg(path.read_bytes(), "cache")
    # At source size the pack's encoding, from the YUV planes; scaled, OpenCV's BGR (no RGB pass)
    jpeg = (planes_jpeg(_decode(video, video_frame, None, "yuv420p")) if width is None
            else bgr_jpeg(_decode(video, video_frame, width, "bgr24")))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{threading.get_ident()}.part")  # concurrent requests for one frame
    tmp.write_bytes(jpeg)
    tmp.replace(path)
    return FrameJpeg(jpeg, "decoded")
