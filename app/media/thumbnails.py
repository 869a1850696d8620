"""Evidence images: a track's frame cropped around its box with the mask outline burnt in."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from app.media.frames import decode_frame
from app.media.jpeg import bgr_jpeg
from app.pipeline.tracking.masks import rle_decode

OUTLINE_BGR = (40, 40, 230)


def outline_jpeg(rgb: np.ndarray, box: tuple[float, float, float, float], mask: np.ndarray | None,
                 margin: float = 0.6, min_side: int = 96, quality: int = 88) -> bytes:
    """JPEG of the region around `box` (grown by `margin` of its size), mask outline in red."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    h, w = bgr.shape[:2]
    if mask is not None:
        if mask.shape != (h, w):
            mask = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(bgr, contours, -1, OUTLINE_BGR, max(1, round(w / 400)))
    else:
        x0, y0, x1, y1 = (int(round(v)) for v in box)
        cv2.rectangle(bgr, (x0, y0), (x1, y1), OUTLINE_BGR, max(1, round(w / 400)))
    x0, y0, x1, y1 = box
    side = max(x1 - x0, y1 - y0, min_side / (1 + 2 * margin))
    cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, side * (0.5 + margin)
    ix0, iy0 = max(0, int(cx - half)), max(0, int(cy - half))
    ix1, iy1 = min(w, int(cx + half)), min(h, int(cy + half))
    return bgr_jpeg(bgr[iy0:iy1, ix0:ix1], quality)


def frame_outline(video: Path, frame: int, box: tuple[float, float, float, float], mask_rle: dict | None) -> bytes:
    """The outline JPEG of a track at one of its frames, from the video and the stored mask (RLE)."""
    return outline_jpeg(decode_frame(video, frame), box, None if mask_rle is None else rle_decode(mask_rle))
