"""Constructed Layer 4 inputs: tracks with hand-set frames, nodes and crops (no synth, no Layer 1/2)."""

from __future__ import annotations

import cv2
import numpy as np

from app.pipeline.identity import TrackInput, TrackView


def render_lesion(lesion: int, view: int, size: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """RGB crop + mask of lesion `lesion` seen in its `view`-th way (rotation, scale, brightness vary).

    Each lesion has its own hue, blob shape and spot texture; the mucosa around it is shared pink."""
    rng = np.random.default_rng(1000 + lesion)
    hue = rng.uniform(0, 180)
    spots = rng.uniform(0, 1, (size * 2, size * 2)) > rng.uniform(0.6, 0.95)
    spot_img = cv2.GaussianBlur(spots.astype(np.float32), (0, 0), rng.uniform(1.0, 3.0))
    radius = rng.uniform(0.22, 0.32) * size
    vr = np.random.default_rng(lesion * 97 + view)
    angle = vr.uniform(-40, 40)
    scale = vr.uniform(0.85, 1.15)
    gain = vr.uniform(0.75, 1.1)
    bg = np.random.default_rng(7 + view * 13 + lesion * 5).normal(0, 6, (size, size, 3))
    img = np.zeros((size, size, 3), np.float32)
    img[...] = (205, 110, 115)
    img += bg
    yy, xx = np.mgrid[:size, :size].astype(np.float32)
    c = size / 2
    r = radius * scale
    mask = ((xx - c) / r) ** 2 + ((yy - c) / (r * 0.8)) ** 2 <= 1.0
    rot = cv2.getRotationMatrix2D((size, size), angle, scale)
    tex = cv2.warpAffine(spot_img, rot, (size * 2, size * 2))[size // 2:size // 2 + size, size // 2:size // 2 + size]
    hsv = np.zeros((size, size, 3), np.uint8)
    hsv[..., 0] = int(hue)
    hsv[..., 1] = np.clip(120 + 100 * tex, 0, 255).astype(np.uint8)
    hsv[..., 2] = np.clip(150 + 90 * tex, 0, 255).astype(np.uint8)
    lesion_rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).astype(np.float32)
    img[mask] = lesion_rgb[mask]
    img = np.clip(img * gain, 0, 255).astype(np.uint8)
    return img, mask


def make_track(track_id: int, start: int, stop: int, lesion: int, nodes: int | list[int] | None = None,
               outside: list[int] | None = None, views: int = 2, view_offset: int = 0) -> TrackInput:
    frames = np.arange(start, stop)
    out = np.isin(frames, outside or [])
    node_arr = None
    if nodes is not None:
        node_arr = np.full(frames.shape, -1) if isinstance(nodes, int) and nodes < 0 else (
            np.full(frames.shape, nodes) if isinstance(nodes, int) else np.resize(np.asarray(nodes), frames.shape))
    tv = []
    for k in range(views):
        crop, mask = render_lesion(lesion, view_offset + k)
        frame = int(frames[min(len(frames) - 1, k * (len(frames) - 1) // max(views - 1, 1))])
        tv.append(TrackView(frame=frame, crop=crop, mask=mask, role="representative" if k == 0 else "other"))
    return TrackInput(track_id=track_id, frames=frames, outside=out, views=tv, nodes=node_arr)
