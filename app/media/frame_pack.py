"""The frame pack: every registry frame of a procedure as a JPEG at source size, written while Layer 1
decodes the video anyway, so that the frame endpoint answers any frame with one read.

Without it a frame the server has not shown before costs a decode from the nearest earlier keyframe:
about 25 frames on average at 1240x1080 (libx264 places keyframes every 20-250 frames), 130 ms at p95 on
an idle 2-core machine and 350 ms beside a busy worker. With it the cost is a file read, whatever the
worker does.

Two files, both append-only while written: `frames.jpgs`, the JPEGs back to back, and `frames.idx`, one
(video frame, offset, length) entry per registry frame in registry order, each appended only once its
JPEG is in `frames.jpgs`. A reader therefore serves the frames written so far while Layer 1 still runs,
and checks each entry's frame and JPEG markers, so a pack being rewritten is never served wrongly (it
falls back to decoding). `frames.done` marks a pack that holds every registry frame."""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import queue
import struct
import threading
from pathlib import Path

from app.media.jpeg import JPEG_QUALITY, planes_jpeg
from app.pipeline.video import YuvPlanes

log = logging.getLogger(__name__)

PACK = "pack"      # the pack's folder inside a procedure's frame cache
DATA, INDEX, DONE, LOCK = "frames.jpgs", "frames.idx", "frames.done", "frames.lock"
_ENTRY = struct.Struct("<qqq")  # video frame, offset into DATA, length
_DEPTH = 4                      # frames waiting for the encoder (the decoder's buffers: 2 MB at 1240x1080)
_STOP = object()


def packed_frame(folder: Path, video_frame: int, stride: int) -> bytes | None:
    """The JPEG of `video_frame` from the pack in `folder`, or None when the pack does not hold it (yet)."""
    if video_frame < 0 or video_frame % stride:
        return None
    try:
        with open(folder / INDEX, "rb") as idx:
            idx.seek(video_frame // stride * _ENTRY.size)
            raw = idx.read(_ENTRY.size)
        if len(raw) < _ENTRY.size:
            return None
        frame, offset, length = _ENTRY.unpack(raw)
        if frame != video_frame:
            return None
        with open(folder / DATA, "rb") as data:
            data.seek(offset)
            jpeg = data.read(length)
    except FileNotFoundError:
        return None
    if len(jpeg) != length or not (jpeg.startswith(b"\xff\xd8") and jpeg.endswith(b"\xff\xd9")):
        return None  # rewritten between the two reads
    return jpeg


def pack_folder(frame_cache: Path) -> Path:
    return frame_cache / PACK


def is_complete(folder: Path) -> bool:
    return (folder / DONE).is_file()


class FramePackWriter:
    """Receives registry frames (video frame index, YUV planes at source size) in order, and writes the
    pack from a thread of its own, so the JPEG encoding overlaps the decode and Layer 1's features.

    A write error (a full disk) stops the pack, with a warning, and never the caller: the pack only
    makes frames faster, the endpoint decodes whatever it lacks. Closed after an error in the caller
    (a cancelled or failed Layer 1), the frames written stay readable and the pack is not marked done,
    so the next Layer 1 run writes it again."""

    def __init__(self, folder: Path, stride: int, lock_fd: int, quality: int = JPEG_QUALITY) -> None:
        self.folder, self.stride, self.quality = folder, stride, quality
        self._lock_fd = lock_fd
        for name in (DONE, INDEX, DATA):  # a new pack, never appended to an old one
            (folder / name).unlink(missing_ok=True)
        self._data = open(folder / DATA, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self._index = open(folder / INDEX, "wb", buffering=0)  # noqa: SIM115
        self._offset = self.count = 0
        self.error: str | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=_DEPTH)
        self._thread = threading.Thread(target=self._encode, name="frame-pack", daemon=True)
        self._thread.start()

    @classmethod
    def open(cls, folder: Path, stride: int) -> FramePackWriter | None:
        """A writer of the pack in `folder`, or None when a complete pack is there already or another
        process is writing one now."""
        folder.mkdir(parents=True, exist_ok=True)
        if is_complete(folder):
            return None
        fd = os.open(folder / LOCK, os.O_CREAT | os.O_RDWR, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        try:
            return cls(folder, stride, fd)
        except OSError:
            os.close(fd)
            raise

    def __call__(self, video_frame: int, planes: YuvPlanes) -> None:
        if self.error is None:
            self._queue.put((video_frame, planes))

    def _encode(self) -> None:
        while (item := self._queue.get()) is not _STOP:
            if self.error is not None:
                continue  # drain, so the caller never blocks on a stopped pack
            video_frame, planes = item
            try:
                if video_frame != self.count * self.stride:
                    raise ValueError(f"frame {video_frame} arrived as registry frame {self.count}")
                jpeg = planes_jpeg(planes, self.quality)
                self._write(self._data, jpeg)
                self._write(self._index, _ENTRY.pack(video_frame, self._offset, len(jpeg)))
                self._offset += len(jpeg)
                self.count += 1
            except Exception as exc:  # noqa: BLE001 - any failure stops the pack, never the decode feeding it
                self.error = str(exc)
                log.warning("frame pack in %s stopped after %d frames: %s", self.folder, self.count, exc)

    @staticmethod
    def _write(file, payload: bytes) -> None:
        view = memoryview(payload)
        while view:
            view = view[file.write(view):]

    def close(self, complete: bool) -> None:
        self._queue.put(_STOP)
        self._thread.join()
        self._data.close()
        self._index.close()
        try:
            if complete and self.error is None and self.count:
                (self.folder / DONE).write_text(f"{self.count} frames, stride {self.stride}\n")
        except OSError as exc:  # a full disk, or the procedure deleted meanwhile: frames stay decodable
            log.warning("frame pack in %s not marked done: %s", self.folder, exc)
        finally:
            os.close(self._lock_fd)  # releases the lock

    def __enter__(self) -> FramePackWriter:
        return self

    def __exit__(self, exc_type, *exc: object) -> None:
        self.close(complete=exc_type is None)


def frame_pack_writer(folder: Path, stride: int) -> contextlib.AbstractContextManager[FramePackWriter | None]:
    """FramePackWriter.open as a context manager that is a no-op (None) when there is nothing to write."""
    writer = FramePackWriter.open(folder, stride)
    return writer if writer is not None else contextlib.nullcontext(None)
