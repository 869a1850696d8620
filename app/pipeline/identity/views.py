"""Cut the crop Layer 4 compares out of a full frame: the lesion box plus some surrounding mucosa."""

from __future__ import annotations

import cv2
import numpy as np

from app.pipeline.identity.types import TrackView


def crop_box(box: tuple[float, float, float, float], shape: tuple[int, ...],
             margin: float = 0.25) -> tuple[int, int, int, int]:
    """Integer (x0, y0, x1, y1) of `box` grown by `margin` of its size on every side, clipped to the frame."""
    h, w = shape[:2]
    x0, y0, x1, y1 = (float(v) for v in box)
    mx, my = margin * (x1 - x0), margin * (y1 - y0)
    ix0, iy0 = max(0, int(np.floor(x0 - mx))), max(0, int(np.floor(y0 - my)))
    ix1, iy1 = min(w, int(np.ceil(x1 + mx))), min(h, int(np.ceil(y1 + my)))
    if ix1 <= ix0 or iy1 <= iy0:
        raise ValueError(f"box {box} lies outside the {w}x{h} frame")
    return ix0, iy0, ix1, iy1


# 8-bit max channel at or below which a pixel is the scope's never-lit border (app.pipeline.fov uses 12).
BORDER_LEVEL = 12
# Share of a mask's one-pixel outer rim on that border (or beyond the frame) from which the outline
# counts as cut. A lesion next to a dark lumen touches a few such pixels; one cut by the border a run.
CUT_RIM_SHARE = 0.05


def outline_cut(frame_rgb: np.ndarray, mask: np.ndarray) -> bool:
    """Whether the full-frame `mask` meets the frame edge or the black scope border along its outline.

    A lesion sliding out of view keeps a straight (convex) cut edge: a pedunculated polyp whose stalk
    is out of frame reads as a sessile dome (solidity 0.95-0.97 against 0.80-0.91 inside the frame on
    the held-out analyze run of app.synth seed 101), so such a view says nothing about its outline."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return False
    padded = np.pad(m, 1).astype(np.uint8)
    rim = cv2.dilate(padded, np.ones((3, 3), np.uint8)).astype(bool) & ~padded.astype(bool)
    dark = np.pad(np.asarray(frame_rgb).max(axis=2) <= BORDER_LEVEL, 1, constant_values=True)
    total = int(rim.sum())
    return total > 0 and int((rim & dark).sum()) >= CUT_RIM_SHARE * total


def make_view(frame_rgb: np.ndarray, frame_index: int, box: tuple[float, float, float, float],
              mask: np.ndarray | None = None, role: str = "representative", margin: float = 0.25) -> TrackView:
    """A TrackView from a full RGB frame, the track's box there and its full-frame mask (box if None)."""
    x0, y0, x1, y1 = crop_box(box, frame_rgb.shape, margin)
    if mask is None:
        mask = np.zeros(frame_rgb.shape[:2], dtype=bool)
        bx0, by0, bx1, by1 = (int(round(v)) for v in box)
        mask[max(by0, 0):by1, max(bx0, 0):bx1] = True
    crop = np.ascontiguousarray(frame_rgb[y0:y1, x0:x1])
    full = np.asarray(mask, dtype=bool)
    sub = np.ascontiguousarray(full[y0:y1, x0:x1])
    return TrackView(frame=int(frame_index), crop=crop, mask=sub, role=role, cut=outline_cut(frame_rgb, full))


def spread_view_frames(frames: np.ndarray, sizes: np.ndarray, representative: int | None = None,
                       n: int = 8) -> list[tuple[int, str]]:
    """Which of a track's visible `frames` to cut views from, with their roles, at most `n` distinct.

    Representative (given, else the largest `sizes`, e.g. box area), first and last, then the largest
    in each of `n - 3` equal slices of the frames: every view pair is compared and the best counts, so
    views spread over the track meet the other track's viewpoint more often than three do."""
    frames = np.asarray(frames, dtype=np.int64)
    sizes = np.asarray(sizes, dtype=np.float64)
    if frames.size == 0 or frames.shape != sizes.shape:
        raise ValueError("need one size per visible frame, and at least one frame")
    rep = int(frames[int(np.argmax(sizes))]) if representative is None else int(representative)
    chosen = [(rep, "representative"), (int(frames[0]), "first"), (int(frames[-1]), "last")]
    extra = n - len(chosen)
    if extra > 0:
        for part in np.array_split(np.arange(frames.size), extra):
            if part.size:
                chosen.append((int(frames[part[int(np.argmax(sizes[part]))]]), "other"))
    out: list[tuple[int, str]] = []
    for f, role in chosen[:max(n, 1)]:
        if f not in [g for g, _ in out]:
            out.append((f, role))
    return out
