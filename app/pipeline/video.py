"""Video probing and decoding (PyAV). Frames come out as RGB uint8 (H, W, 3).

Frame numbers are decode-order indices of the video's frames (0-based), the same numbering every
output of the project uses; timestamps come from the stream's pts, not from index / fps."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TypeVar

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
        reason = getattr(exc, "strerror", None) or exc.__class__.__name__
        raise VideoError(f"not a readable video file ({reason})") from exc
    if not container.streams.video:
        container.close()
        raise VideoError("the file holds no video stream")
    return container


def damaged(frame: int, exc: BaseException) -> VideoError:
    """A decode failure part-way through, in words: where, and what to do about it. The raw FFmpeg
    message (`avcodec_send_packet()`) tells a physician nothing; the frame tells where the file broke."""
    reason = getattr(exc, "strerror", None) or exc.__class__.__name__
    return VideoError(f"the video is damaged near frame {frame}: its data there cannot be decoded ({reason}); "
                      "re-export or re-encode the video and upload it again")


def _fps(stream: av.video.stream.VideoStream) -> float:
    rate = stream.average_rate or stream.guessed_rate
    return float(rate) if rate else 0.0


def check_decodable(path: Path) -> VideoInfo:
    """Quick validation for uploads: decode the first frame and one near the end.

    frame_count here comes from the container header and is provisional; `scan` gives the exact one."""
    container = _open(path)
    try:
        stream = container.streams.video[0]
        try:
            first = next(container.decode(stream), None)
        except (av.error.InvalidDataError, av.error.FFmpegError) as exc:
            raise VideoError(f"no frame could be decoded ({exc})") from exc
        if first is None:
            raise VideoError("the video has no decodable frames")
        if stream.duration and stream.time_base:
            try:
                container.seek(int(stream.duration * 0.9), stream=stream)
                next(container.decode(stream), None)
            except (av.error.InvalidDataError, av.error.FFmpegError) as exc:
                raise VideoError(f"the video is damaged past its start ({exc})") from exc
        fps = _fps(stream) or 25.0
        count = int(stream.frames or 0)
        return VideoInfo(width=first.width, height=first.height, fps=fps, frame_count=count,
                         duration_s=count / fps, codec=stream.codec_context.name)
    finally:
        container.close()


def scan(path: Path) -> tuple[VideoInfo, np.ndarray]:
    """Exact frame count and per-frame timestamps (s) from the packets, without decoding them all."""
    info = check_decodable(path)
    container = _open(path)
    try:
        stream = container.streams.video[0]
        base = float(stream.time_base) if stream.time_base else 0.0
        pts = [p.pts for p in container.demux(stream) if p.size > 0]
    finally:
        container.close()
    if not pts:
        raise VideoError("the video has no frames")
    if any(p is None for p in pts) or base == 0.0:
        times = np.arange(len(pts), dtype=np.float64) / info.fps
    else:
        times = np.sort(np.asarray(pts, dtype=np.float64)) * base
        times -= times[0]
    count = len(times)
    fps = info.fps if info.fps > 0 else (count - 1) / max(times[-1], 1e-9)
    return (VideoInfo(width=info.width, height=info.height, fps=fps, frame_count=count,
                      duration_s=count / fps, codec=info.codec), times)


def probe(path: Path) -> VideoInfo:
    """Validated metadata with the exact frame count."""
    return scan(path)[0]


@dataclass(frozen=True)
class YuvPlanes:
    """A decoded frame at source size as 4:2:0 planes, views of the decoder's own buffers (no copy, no
    colour conversion). `full_range` False: studio range (Y 16-235), what nearly every video holds."""

    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    full_range: bool


def _planes(frame: av.VideoFrame) -> YuvPlanes:
    if frame.format.name not in ("yuv420p", "yuvj420p"):  # 4:2:2, 4:4:4, 10-bit, NV12: converted once
        frame = frame.reformat(format="yuv420p")
    half = ((frame.width + 1) // 2, (frame.height + 1) // 2)
    y, u, v = (np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)[:h, :w]  # rows are padded
               for plane, (w, h) in zip(frame.planes, ((frame.width, frame.height), half, half), strict=True))
    return YuvPlanes(y, u, v, full_range=frame.format.name == "yuvj420p")


FullFrameSink = Callable[[int, YuvPlanes], None]


def _resized(frame: av.VideoFrame, width: int | None, fmt: str = "rgb24", interpolation: str | None = None
             ) -> np.ndarray:
    """The frame out of YUV, in `fmt` (rgb24, or bgr24 for OpenCV), scaled down to `width` (with the
    scaler's `interpolation`, e.g. "AREA"; None: its bilinear default)."""
    if width is None or width >= frame.width:
        return frame.to_ndarray(format=fmt)
    height = max(2, round(frame.height * width / frame.width))
    return frame.to_ndarray(format=fmt, width=width, height=height, interpolation=interpolation)


def as_decoded(rgb: np.ndarray, width: int | None = None, interpolation: str | None = None) -> np.ndarray:
    """An RGB image as a stage would get it decoded from a video: through 4:2:0 YUV, and scaled to
    `width` the way the decoder scales (what evaluation needs to score a stage on its own frames)."""
    return _resized(av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24").reformat(format="yuv420p"),
                    width, interpolation=interpolation)


def iter_frames(path: Path, stride: int = 1, width: int | None = None,
                start: int = 0, stop: int | None = None, interpolation: str | None = None
                ) -> Iterator[tuple[int, np.ndarray]]:
    """Sequential decode of frames start, start+stride, ... < stop as (video frame index, rgb)."""
    container = _open(path)
    index = -1
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for index, frame in enumerate(container.decode(stream)):
            if stop is not None and index >= stop:
                break
            if index >= start and (index - start) % stride == 0:
                yield index, _resized(frame, width, interpolation=interpolation)
    except av.error.FFmpegError as exc:
        raise damaged(index + 1, exc) from exc
    finally:
        container.close()


@dataclass(frozen=True)
class DecodedFrame:
    index: int
    time_s: float
    rgb: np.ndarray
    source_width: int
    source_height: int


def iter_decoded(path: Path, stride: int = 1, width: int | None = None,
                 full: FullFrameSink | None = None) -> Iterator[DecodedFrame]:
    """Like iter_frames, with each frame's pts time and source size (the frame registry needs both).

    `full`, when given, is handed each yielded frame at source size as well (its YUV planes), from the
    same decode: what a second pass over the video would otherwise decode again."""
    path = Path(path)
    packets = _packet_index(str(path.resolve()), *_identity(path)) if stride > 1 else None
    container = _open(path)
    index = -1
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        decoded = (_decoded(container, stream, packets.index, lambda at: at % stride == 0)
                   if packets is not None and packets.seekable else enumerate(container.decode(stream)))
        for index, frame in decoded:
            if index % stride == 0:
                time_s = float(frame.time) if frame.time is not None else float("nan")
                if full is not None:
                    full(index, _planes(frame))
                yield DecodedFrame(index, time_s, _resized(frame, width), frame.width, frame.height)
    except av.error.FFmpegError as exc:
        raise damaged(index + 1, exc) from exc
    finally:
        container.close()


def _decoded(container: av.container.InputContainer, stream: av.video.stream.VideoStream,
             index: dict[int, int], needed: Callable[[int], bool]) -> Iterator[tuple[int, av.VideoFrame]]:
    """(frame number, frame) from the container's position on, less the non-reference frames not
    `needed`: no other frame is predicted from them, so the rest decode exactly as in a full pass.
    With B-frames that is about a quarter of the frames at stride 2 and most of those before a jump's
    target; without them, none. Numbers are pts ranks (`index`, from _packet_index)."""
    context = stream.codec_context
    for packet in container.demux(stream):
        at = None if packet.pts is None else index.get(packet.pts)
        context.skip_frame = "DEFAULT" if at is None or needed(at) else "NONREF"
        for frame in packet.decode():
            at = index.get(frame.pts)
            if at is None:
                raise VideoError(f"decoded a frame with unknown pts {frame.pts}")
            yield at, frame


T = TypeVar("T")
_DONE = object()


@dataclass(frozen=True)
class _Failed:
    error: BaseException


def prefetched(items: Iterator[T], depth: int = 16) -> Iterator[T]:
    """`items` produced by a background thread up to `depth` ahead of the consumer.

    PyAV decodes and rescales with the GIL released, and so does OpenCV, so a per-frame consumer
    (features) and the decoder overlap on two cores instead of taking turns. An error in the producer
    is raised in the consumer; closing the consumer early stops the producer."""
    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer, raised there
            put(_Failed(exc))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    worker = threading.Thread(target=produce, name="prefetch", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                return
            if isinstance(item, _Failed):
                raise item.error
            yield item
    finally:
        stop.set()
        worker.join()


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


@dataclass(frozen=True)
class _PacketIndex:
    seekable: bool  # every packet has its own presentation timestamp
    pts: list[int]  # sorted: frame i's pts
    index: dict[int, int]  # pts -> frame
    keys: list[int]  # the keyframes' pts, sorted
    key_of: np.ndarray  # frame -> the keyframe at or before it: what a seek to it decodes from


def _identity(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_size, stat.st_mtime_ns


@lru_cache(maxsize=16)
def _packet_index(path: str, size: int, mtime_ns: int) -> _PacketIndex:
    """One pass over the file's packets, kept per file (by path, size and time): every part job of a
    procedure opens the same video, and indexing 45,000 packets each time cost 6 % of a procedure."""
    container = _open(Path(path))
    try:
        stream = container.streams.video[0]
        pts: list[int] | None = []
        keys = []
        for packet in container.demux(stream):
            if packet.size == 0:
                continue
            if packet.pts is None:
                pts = None
                break
            pts.append(packet.pts)
            if packet.is_keyframe:
                keys.append(packet.pts)
    finally:
        container.close()
    if not pts or len(set(pts)) != len(pts):
        return _PacketIndex(False, [], {}, [], np.zeros(0, np.int64))
    ordered = sorted(pts)
    keys = sorted(keys) or [ordered[0]]
    key_set = set(keys)
    key_of = np.maximum.accumulate([i if p in key_set else 0 for i, p in enumerate(ordered)])
    return _PacketIndex(True, ordered, {p: i for i, p in enumerate(ordered)}, keys, key_of)


class VideoFrames:
    """Random-access windows of a video, decoded at `width`, using keyframe seeks.

    Frame numbers are ranks of presentation timestamps (the same numbering as video.iter_frames);
    if the stream lacks usable timestamps it falls back to sequential decoding from frame 0."""

    def __init__(self, path: Path, width: int | None = None, interpolation: str | None = None):
        self.path = Path(path)
        self.width = width
        self.interpolation = interpolation  # the scaler's, when frames are scaled to `width` (see _resized)
        self._container = _open(self.path)
        stream = self._container.streams.video[0]
        self.source_size = (stream.codec_context.width, stream.codec_context.height)
        index = _packet_index(str(self.path.resolve()), *_identity(self.path))
        self.seekable = index.seekable
        if self.seekable:
            self._pts, self._index, self._keys, self._key_of = index.pts, index.index, index.keys, index.key_of
            self.frame_count = len(self._pts)
        else:
            self.frame_count = sum(1 for _ in iter_frames(self.path))
        self._decoder: Iterator[av.VideoFrame] | None = None  # read()'s, positioned before frame _next
        self._next = -1
        self._want = 0  # the frame _frame decodes towards

    def close(self) -> None:
        self._container.close()

    def __enter__(self) -> VideoFrames:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def frames(self, start: int, stop: int, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """(index, rgb) for start, start+stride, ... < stop, in order, decoded lazily."""
        start, stop = max(0, start), min(stop, self.frame_count)
        if start >= stop:
            return
        if not self.seekable:
            yield from iter_frames(self.path, stride, self.width, start=start, stop=stop, interpolation=self.interpolation)
            return
        target = self._pts[start]
        key = max((k for k in self._keys if k <= target), default=self._keys[0])
        stream = self._container.streams.video[0]
        self._container.seek(key, stream=stream, backward=True, any_frame=False)
        self._decoder = None  # read()'s place is lost with this seek

        def needed(at: int) -> bool:
            return start <= at < stop and (at - start) % stride == 0

        reached = start
        try:
            for index, frame in _decoded(self._container, stream, self._index, needed):
                if index >= stop:
                    return
                reached = max(reached, index + 1)
                if needed(index):
                    yield index, _resized(frame, self.width, interpolation=self.interpolation)
        except av.error.FFmpegError as exc:
            raise damaged(reached, exc) from exc

    def read(self, index: int, fmt: str = "rgb24") -> np.ndarray | None:
        """Frame `index` in `fmt` (rgb24 or bgr24), or None past the end. The decoder keeps its place
        between calls: it goes on from there, or seeks when the frame's keyframe lies nearer, so a step
        forward costs one frame and a jump the frames since its keyframe; only the asked frame is
        converted out of YUV. Not thread-safe: one caller at a time."""
        frame = self._frame(index)
        return None if frame is None else _resized(frame, self.width, fmt, self.interpolation)

    def read_planes(self, index: int) -> YuvPlanes | None:
        """Frame `index` at source size as its YUV planes (see read), or None past the end."""
        frame = self._frame(index)
        return None if frame is None else _planes(frame)

    def _frame(self, index: int) -> av.VideoFrame | None:
        if not 0 <= index < self.frame_count:
            return None
        if not self.seekable:  # no timestamps to seek by: decode from the start
            container = _open(self.path)
            try:
                return next((f for i, f in enumerate(container.decode(video=0)) if i == index), None)
            finally:
                container.close()
        stream = self._container.streams.video[0]
        self._want = index
        if self._decoder is None or not self._key_of[index] <= self._next <= index:
            self._container.seek(self._pts[int(self._key_of[index])], stream=stream, backward=True, any_frame=False)
            # Frames after the target are all decoded: a step forward may ask for them next.
            self._decoder = _decoded(self._container, stream, self._index, lambda at: at >= self._want)
            self._next = -1
        try:
            for at, frame in self._decoder:
                self._next = at + 1
                if at == index:
                    return frame
                if at > index:  # the stream lacks that frame
                    break
        except VideoError:
            self._decoder = None
            raise
        except av.error.FFmpegError as exc:
            self._decoder = None
            raise damaged(index, exc) from exc
        self._decoder = None
        return None

    def pick(self, indices: Iterable[int]) -> Iterator[tuple[int, np.ndarray]]:
        """(index, rgb) for exactly the asked frames, in order, each decoded once (see read: a track's
        48 frames spread over 600 cost 600 decodes, not 600 images)."""
        wanted = sorted({int(i) for i in indices})
        if not self.seekable and wanted:  # no seeking: one pass from the start, not one per frame
            keep = set(wanted)
            yield from ((i, rgb) for i, rgb in self.frames(max(wanted[0], 0), wanted[-1] + 1) if i in keep)
            return
        for index in wanted:
            rgb = self.read(index)
            if rgb is not None:
                yield index, rgb

    def backward(self, start: int, stop: int, stride: int = 1, window: int = 64) -> Iterator[tuple[int, np.ndarray]]:
        """start, start-stride, ... > stop (stop exclusive, may be -1), decoded window by window.

        A window never reaches back past the keyframe its last frame is decoded from: the seek lands
        there anyway, so each group of frames between keyframes is decoded about once (the decoder
        still reads a few frames past a window's end to hand on its last B-frames), where windows of
        a fixed length decoded the frames between a keyframe and the window's start once per window.
        `window` (frames yielded) bounds the memory when keyframes are far apart."""
        hi = min(start, self.frame_count - 1)
        hi = start - (-(-(start - hi) // stride)) * stride  # on the stride grid of `start`
        stop = max(stop, -1)  # no frame before the first
        while hi > stop:
            lo = max(stop + 1, hi - stride * (window - 1))
            if self.seekable:
                lo = max(lo, int(self._key_of[hi]))
            lo = hi - ((hi - lo) // stride) * stride  # stay on the stride grid of `start`
            chunk = list(self.frames(lo, hi + 1, stride))
            yield from reversed(chunk)
            hi = lo - stride
