"""Small real videos for tests, written with PyAV (H.264)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import av
import numpy as np


def encode(path: Path, images: Iterable[np.ndarray], fps: int = 25, options: dict[str, str] | None = None) -> Path:
    """RGB images (all one size) as an H.264 file; `options` are libx264's (GOP, B-frames...)."""
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.pix_fmt = "yuv420p"
        if options:
            stream.options = options
        for i, rgb in enumerate(images):
            if i == 0:
                stream.height, stream.width = rgb.shape[:2]
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def write_video(path: Path, frames: int = 12, size: tuple[int, int] = (64, 48), fps: int = 25) -> Path:
    width, height = size

    def image(i: int) -> np.ndarray:
        rgb = np.zeros((height, width, 3), np.uint8)
        rgb[..., 0] = (i * 20) % 255
        rgb[:, (i * 3) % width, 1] = 255
        return rgb

    return encode(path, map(image, range(frames)), fps)


def write_panning_video(path: Path, frames: int = 60, size: tuple[int, int] = (128, 96), fps: int = 25,
                        seed: int = 0) -> Path:
    """A camera panning over a smooth random texture and back: features to map and places revisited."""
    import cv2

    width, height = size
    rng = np.random.default_rng(seed)
    canvas = cv2.GaussianBlur(rng.integers(0, 255, (height, width * 4, 3), dtype=np.uint8), (0, 0), 2.0)
    half = frames // 2
    offsets = [int(i * (3 * width) / max(half - 1, 1)) for i in range(half)]
    offsets += offsets[::-1][: frames - half]
    return encode(path, (np.ascontiguousarray(canvas[:, x:x + width]) for x in offsets), fps)


def write_blob_video(path: Path, frames: int = 30, size: tuple[int, int] = (160, 120), fps: int = 25,
                     hidden: range = range(0)) -> Path:
    """A red disc gliding over a textured pink background (a lesion-like target to track); it is
    out of view during the frames in `hidden`."""
    import cv2

    width, height = size
    rng = np.random.default_rng(3)
    base = np.zeros((height, width, 3), np.uint8)
    base[...] = (190, 90, 95)
    noise = cv2.GaussianBlur(rng.normal(0, 25, (height, width)).astype(np.float32), (0, 0), 3)
    base = np.clip(base + noise[..., None], 0, 255).astype(np.uint8)

    def image(i: int) -> np.ndarray:
        rgb = base.copy()
        if i not in hidden:
            cx, cy = 40 + 2 * i, 60
            cv2.circle(rgb, (cx, cy), 14, (150, 20, 30), -1)
            cv2.circle(rgb, (cx - 4, cy - 4), 4, (230, 160, 160), -1)
        return rgb

    return encode(path, map(image, range(frames)), fps)


def blob_box(i: int) -> list[float]:
    cx, cy = 40 + 2 * i, 60
    return [cx - 14.0, cy - 14.0, cx + 14.0, cy + 14.0]


def damage(path: Path, out: Path, at: float = 0.5, length: int = 2000) -> Path:
    """A copy of the video with `length` bytes zeroed `at` (a share of the file) into it: the container
    and its start still read, the frames whose data lay there do not decode."""
    data = bytearray(path.read_bytes())
    start = int(len(data) * at)
    data[start:start + length] = bytes(min(length, len(data) - start))
    out.write_bytes(bytes(data))
    return out
