"""Exact decoded frames for the browser (JPEG, cached on disk per procedure and width), the track
outlines and the record's images.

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

import av
import cv2
import numpy as np

from app.pipeline.video import VideoError, VideoFrames

JPEG_QUALITY = 88
_OPEN_MAX = 4


class _Reader:
    """A decoder positioned in the video. Frame numbers are ranks of presentation timestamps, the
    numbering of app.pipeline.video; a stream without usable timestamps goes through VideoFrames,
    which decodes it from the start."""

    def __init__(self, video: Path, width: int | None):
        self.path = video
        self.width = width
        self.lock = threading.Lock()
        self._container = av.open(str(video))
        self._stream = self._container.streams.video[0]
        pts, keys = [], []
        for packet in self._container.demux(self._stream):
            if packet.size == 0:
                continue
            if packet.pts is None:
                pts = None
                break
            pts.append(packet.pts)
            if packet.is_keyframe:
                keys.append(packet.pts)
        self._fallback: VideoFrames | None = None
        if not pts or len(set(pts)) != len(pts):
            self._container.close()
            self._fallback = VideoFrames(video, width=width)
            self.frame_count = self._fallback.frame_count
            return
        self._pts = sorted(pts)
        self._index = {p: i for i, p in enumerate(self._pts)}
        key_set = set(keys) or {self._pts[0]}
        # For each frame, the index of the keyframe at or before it: what a seek to it must decode from.
        self._key_of = np.maximum.accumulate([i if p in key_set else 0 for i, p in enumerate(self._pts)])
        self.frame_count = len(self._pts)
        self._frames = None  # the decode generator, positioned just before frame self._next
        self._next = -1

    def read(self, index: int, fmt: str) -> np.ndarray | None:
        """Frame `index` as an (H, W, 3) array in `fmt` ("rgb24" or "bgr24"), or None past the end."""
        if self._fallback is not None:
            rgb = next((f for _, f in self._fallback.frames(index, index + 1)), None)
            return None if rgb is None or fmt == "rgb24" else np.ascontiguousarray(rgb[..., ::-1])
        if not 0 <= index < self.frame_count:
            return None
        # Decoding on from where the decoder is costs index - next frames; a seek costs index - key.
        if self._frames is None or not self._key_of[index] <= self._next <= index:
            self._container.seek(self._pts[int(self._key_of[index])], stream=self._stream, backward=True,
                                 any_frame=False)
            self._frames = self._container.decode(self._stream)
            self._next = -1
        try:
            for frame in self._frames:
                at = self._index.get(frame.pts)
                if at is None:
                    raise VideoError(f"decoded a frame with unknown pts {frame.pts} after seeking")
                self._next = at + 1
                if at == index:
                    return self._convert(frame, fmt)
                if at > index:
                    break
        except (av.error.InvalidDataError, av.error.FFmpegError) as exc:
            self._frames = None
            raise VideoError(f"decoding failed near frame {index}: {exc}") from exc
        self._frames = None
        return None

    def _convert(self, frame: av.VideoFrame, fmt: str) -> np.ndarray:
        if self.width is None or self.width >= frame.width:
            return frame.to_ndarray(format=fmt)
        height = max(2, round(frame.height * self.width / frame.width))
        return frame.to_ndarray(format=fmt, width=self.width, height=height)

    def close(self) -> None:
        if self._fallback is not None:
            self._fallback.close()
        else:
            self._container.close()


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


def _decode(video: Path, video_frame: int, width: int | None, fmt: str) -> np.ndarray:
    reader = _reader(video, width)
    with reader.lock:
        image = reader.read(video_frame, fmt)
    if image is None:
        raise IndexError(f"frame {video_frame} is beyond the end of the video")
    return image


def decode_frame(video: Path, video_frame: int, width: int | None = None) -> np.ndarray:
    """One exact frame (RGB), at source size or scaled to `width`."""
    return _decode(video, video_frame, width, "rgb24")


def frame_jpeg(video: Path, cache_dir: Path, video_frame: int, width: int | None = None) -> Path:
    """Path of the cached JPEG of `video_frame` (decoded and written on first request)."""
    path = cache_dir / f"w{width or 0}" / f"{video_frame}.jpg"
    if path.is_file():
        return path
    bgr = _decode(video, video_frame, width, "bgr24")  # OpenCV's layout: no RGB pass, no channel swap
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{threading.get_ident()}.part")  # concurrent requests for one frame
    tmp.write_bytes(data.tobytes())
    tmp.replace(path)
    return path
