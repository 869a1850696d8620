"""A small stand-in procedure for Layer 1 tests: a camera scanning a textured strip forward (insertion)
and back (withdrawal), through an octagonal field of view with a moving light fall-off.

Ground truth is the camera's place along the strip (pixels of the strip: the 'arc length')."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import av
import cv2
import numpy as np


@dataclass
class StripTruth:
    video_path: Path
    arc_length: np.ndarray          # (F,) per video frame, strip pixels
    fps: float
    fov_mask: np.ndarray            # (H, W) bool at source size
    size: tuple[int, int]           # (w, h)


def octagon_mask(w: int, h: int, cut: float = 0.22, margin: float = 0.03) -> np.ndarray:
    x0, y0, x1, y1 = margin * w, margin * h, (1 - margin) * w, (1 - margin) * h
    cx, cy = cut * (x1 - x0), cut * (y1 - y0)
    pts = np.array([[x0 + cx, y0], [x1 - cx, y0], [x1, y0 + cy], [x1, y1 - cy], [x1 - cx, y1],
                    [x0 + cx, y1], [x0, y1 - cy], [x0, y0 + cy]], np.int32)
    m = np.zeros((h, w), np.uint8)
    cv2.fillPoly(m, [pts], 1)
    return m.astype(bool)


def strip_texture(length: int, height: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.zeros((height, length), np.float32)
    for sigma, amp in ((1.5, 0.35), (5, 0.5), (18, 0.9)):
        n = cv2.GaussianBlur(rng.standard_normal((height, length)).astype(np.float32), (0, 0), sigma)
        base += amp * n / (n.std() + 1e-6)
    tex = np.empty((height, length, 3), np.float32)
    tex[..., 0] = 175 + 22 * base
    tex[..., 1] = 95 + 18 * base
    tex[..., 2] = 90 + 14 * base
    img = np.clip(tex, 0, 255).astype(np.uint8)
    for _ in range(length // 12):     # vessels: dark thin random polylines
        p = rng.uniform([0, 0], [length, height])
        pts = [p]
        for _ in range(6):
            p = p + rng.normal(0, 14, 2)
            pts.append(p)
        cv2.polylines(img, [np.array(pts, np.int32)], False, (120, 40, 50), int(rng.integers(1, 3)),
                      cv2.LINE_AA)
    return img


def camera_path(frames: int, travel: float, rng: np.random.Generator) -> np.ndarray:
    """Forward over the first half, back to the start over the second, with a wobble and pauses."""
    t = np.linspace(0, 1, frames)
    x = travel * np.where(t < 0.5, t / 0.5, (1 - t) / 0.5)
    wobble = np.cumsum(rng.normal(0, 0.6, frames))
    wobble -= np.convolve(wobble, np.ones(31) / 31, mode="same")
    return np.clip(x + wobble, 0, travel)


def make_strip_video(out_dir: Path, frames: int = 360, size: tuple[int, int] = (256, 224),
                     travel: float = 700.0, seed: int = 3, fps: float = 25.0,
                     render_size: tuple[int, int] | None = None, name: str = "strip.mp4") -> StripTruth:
    """render_size: draw at this size and upscale to `size` (benchmarks need big frames fast)."""
    out_w, out_h = size
    w, h = render_size or size
    rng = np.random.default_rng(seed)
    view = int(h * 1.1)                       # strip pixels seen across the frame height
    tex = strip_texture(int(travel) + 2 * view + 8, view + 8, seed)
    x = camera_path(frames, travel, rng)
    mask = octagon_mask(w, h)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
    path = Path(out_dir) / name
    container = av.open(str(path), "w")
    stream = container.add_stream("libx264", rate=int(fps))
    stream.width, stream.height, stream.pix_fmt = out_w, out_h, "yuv420p"
    stream.options = {"preset": "ultrafast", "crf": "20"}
    scale = view / h
    for i in range(frames):
        angle = 4.0 * np.sin(i / 37.0)
        light = 0.75 + 0.25 * np.sin(i / 23.0)            # distance to the wall changes the exposure
        m = cv2.getRotationMatrix2D((w / 2, h / 2), angle, scale)
        m[0, 2] += x[i] + view / 2 + 4 - w / 2
        m[1, 2] += 4 + view / 2 - h / 2
        img = cv2.warpAffine(tex, m, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_REFLECT)
        shade = light * (1.05 - 0.55 * r2)[..., None]
        frame = np.clip(img * shade, 0, 255).astype(np.uint8)
        frame[~mask] = 0
        if (w, h) != (out_w, out_h):
            frame = cv2.resize(frame, (out_w, out_h), interpolation=cv2.INTER_LINEAR)
        for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    if (w, h) != (out_w, out_h):
        mask = cv2.resize(mask.astype(np.uint8), (out_w, out_h), interpolation=cv2.INTER_NEAREST).astype(bool)
    return StripTruth(path, x.astype(np.float64), fps, mask, (out_w, out_h))
