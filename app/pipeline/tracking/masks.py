"""Bool masks as JSON-able run-length encodings and as PNG bytes for overlays.

The RLE is COCO's uncompressed form: {"size": [h, w], "counts": [...]}, runs taken over the mask in
column-major (Fortran) order and starting with a run of zeros (possibly of length 0), so any COCO tool
(pycocotools.mask.frPyObjects) reads it unchanged."""

from __future__ import annotations

import cv2
import numpy as np


def rle_encode(mask: np.ndarray) -> dict:
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {m.shape}")
    h, w = m.shape
    flat = m.flatten(order="F").astype(np.int8)
    if flat.size == 0:
        return {"size": [h, w], "counts": []}
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate(([0], change, [flat.size]))
    counts = np.diff(bounds).tolist()
    if flat[0] == 1:
        counts = [0] + counts
    return {"size": [int(h), int(w)], "counts": [int(c) for c in counts]}


def rle_decode(rle: dict) -> np.ndarray:
    try:
        h, w = (int(v) for v in rle["size"])
        counts = np.asarray(rle["counts"], dtype=np.int64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not an uncompressed RLE dict: {exc}") from exc
    if counts.size and (counts < 0).any():
        raise ValueError("RLE counts must be non-negative")
    if int(counts.sum()) != h * w:
        raise ValueError(f"RLE counts sum to {int(counts.sum())}, expected {h * w} for size {h}x{w}")
    values = (np.arange(counts.size) % 2).astype(bool)
    flat = np.repeat(values, counts)
    return flat.reshape((h, w), order="F")


def rle_area(rle: dict) -> int:
    return int(sum(rle["counts"][1::2]))


def mask_to_png(mask: np.ndarray, size: tuple[int, int] | None = None,
                color: tuple[int, int, int] = (255, 64, 64), alpha: int = 110,
                outline: bool = True) -> bytes:
    """RGBA PNG of the mask, transparent elsewhere, for drawing over a frame in the browser.

    size = (width, height) of the frame it will be drawn over (the mask is scaled with nearest
    neighbour, so a working-resolution mask lines up with a source-resolution frame)."""
    m = np.asarray(mask, dtype=bool)
    if size is not None and (m.shape[1], m.shape[0]) != tuple(size):
        m = cv2.resize(m.astype(np.uint8), tuple(int(v) for v in size), interpolation=cv2.INTER_NEAREST) > 0
    h, w = m.shape
    rgba = np.zeros((h, w, 4), dtype=np.uint8)
    rgba[m] = (*color, alpha)
    if outline and m.any():
        edge = m & ~cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        rgba[edge] = (*color, 255)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()
