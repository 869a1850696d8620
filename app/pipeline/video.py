"""Video probing and decoding (PyAV). Frames come out as RGB uint8 (H, W, 3).

Frame numbers are decode-order indices of the video's frames (0-based), the same numbering every
output of the project uses; timestamps come from the stream's pts, not from index / fps."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np


class VideoError(ValueError):
    """The file is not a video this tool can decode; the message says why."""


@dataclass(frozen=True)
class VideoInfo:
    width: int
    height: int
    fps: float
    frame_count: int
    duration_s: float
    codec: str


def _open(path: Path) -> av.container.InputContainer:
    try:
        container = av.open(str(path))
    except (av.error.InvalidDataError, av.error.FFmpegError, OSError) as exc:
        raise VideoError(f"not a readable video file ({exc.__class__.__name__}: {exc})") from exc
    if not container.streams.video:
        container.close()
        raise VideoError("the file holds no video stream")
    return container


def probe(path: Path) -> VideoInfo:
    """Validate by decoding: counts frames by decoding them all (container headers lie)."""
    container = _open(path)
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        codec = stream.codec_context.name
        rate = stream.average_rate or stream.guessed_rate
        fps = float(rate) if rate else 0.0
        count, width, height, last_t = 0, 0, 0, 0.0
        try:
            for frame in container.decode(stream):
                if count == 0:
                    width, height = frame.width, frame.height
                last_t = float(frame.time or 0.0)
                count += 1
        except (av.error.InvalidDataError, av.error.FFmpegError) as exc:
            if count == 0:
                raise VideoError(f"no frame could be decoded ({exc})") from exc
            # A truncated tail still leaves the decoded frames usable; count what decoded.
    finally:
        container.close()
    if count == 0:
        raise VideoError("the video has no decodable frames")
    if fps <= 0:
        fps = (count - 1) / last_t if last_t > 0 else 25.0
    return VideoInfo(width=width, height=height, fps=fps, frame_count=count,
                     duration_s=count / fps, codec=codec)


def _resized(frame: av.VideoFrame, width: int | None) -> np.ndarray:
    if width is None or width >= frame.width:
        return frame.to_ndarray(format="rgb24")
    height = max(2, round(frame.height * width / frame.width))
    return frame.to_ndarray(format="rgb24", width=width, height=height)


def iter_frames(path: Path, stride: int = 1, width: int | None = None,
                start: int = 0, stop: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Sequential decode of frames start, start+stride, ... < stop as (video frame index, rgb)."""
    container = _open(path)
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for index, frame in enumerate(container.decode(stream)):
            if stop is not None and index >= stop:
                break
            if index >= start and (index - start) % stride == 0:
                yield index, _resized(frame, width)
    finally:
        container.close()


def read_frames(path: Path, indices: Iterable[int], width: int | None = None) -> dict[int, np.ndarray]:
    """Exactly the frames asked for, decoded in one pass from the first to the last wanted index."""
    wanted = sorted(set(int(i) for i in indices))
    if not wanted:
        return {}
    keep = set(wanted)
    out: dict[int, np.ndarray] = {}
    for index, rgb in iter_frames(path, 1, width, start=wanted[0], stop=wanted[-1] + 1):
        if index in keep:
            out[index] = rgb
    missing = keep - out.keys()
    if missing:
        raise VideoError(f"frames {sorted(missing)[:5]} are beyond the end of the video")
    return out
