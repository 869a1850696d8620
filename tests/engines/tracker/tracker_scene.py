"""A textured blob (the lesion) moving over a textured, drifting wall, with exact boxes per frame.

Events can be scripted: the blob leaves the frame, is covered by a patch of wall (occlusion), or the
frame is washed out by a white flare. frames are RGB uint8; boxes {frame: (x0, y0, x1, y1)} hold only
frames where part of the blob is visible."""

from __future__ import annotations

from pathlib import Path

import av
import cv2
import numpy as np


def render_blob(n: int = 40, size: tuple[int, int] = (320, 240), radius: int = 24, speed: float = 3.0,
                start_x: float = 90.0, seed: int = 0, occlude_from: int | None = None,
                wash_from: int | None = None) -> tuple[list[np.ndarray], dict[int, tuple]]:
    rng = np.random.default_rng(seed)
    w, h = size
    wall = cv2.GaussianBlur(rng.integers(0, 255, (h, w + 4 * n, 3), dtype=np.uint8), (0, 0), 2.5)
    wall = (0.45 * wall + 0.55 * np.array([170, 80, 70])).astype(np.uint8)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (2 * radius + 1, 2 * radius + 1, 3), dtype=np.uint8), (0, 0), 1.5)
    tex = (0.35 * tex + 0.65 * np.array([215, 150, 70])).astype(np.uint8)
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    ys, xs = np.nonzero(xx ** 2 + (yy * 1.15) ** 2 <= radius ** 2)
    frames, boxes = [], {}
    for i in range(n):
        img = wall[:, 2 * i:2 * i + w].copy()  # the wall drifts slowly (camera motion)
        cx = start_x + speed * i
        cy = h / 2 + 20 * np.sin(i / 8)
        X, Y = (xs + cx - radius).astype(int), (ys + cy - radius).astype(int)
        ok = (X >= 0) & (X < w) & (Y >= 0) & (Y < h)
        occluded = occlude_from is not None and i >= occlude_from
        if ok.any() and not occluded:
            img[Y[ok], X[ok]] = tex[ys[ok], xs[ok]]
            boxes[i] = (float(X[ok].min()), float(Y[ok].min()), float(X[ok].max() + 1), float(Y[ok].max() + 1))
        if wash_from is not None and i >= wash_from:
            img = np.full_like(img, 250)
        frames.append(img)
    return frames, boxes


def write_video(path: Path, frames: list[np.ndarray], fps: int = 25, gop: int = 10) -> Path:
    h, w = frames[0].shape[:2]
    container = av.open(str(path), "w")
    stream = container.add_stream("libx264", rate=fps)
    stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
    stream.options = {"g": str(gop), "crf": "16", "bf": "2"}
    for img in frames:
        for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return path
