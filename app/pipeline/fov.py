"""Endoscope field-of-view mask, detected once per procedure.

Real endoscope video has a fixed black surround (octagonal or circular) around the optics' image.
Features on that border are identical in every frame and would make all frames look alike, so every
descriptor and every geometric check is restricted to the mask found here."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np


@dataclass(frozen=True)
class FovParams:
    sample_frames: int = 120        # registry frames looked at (the first ones of the procedure)
    border_level: int = 12          # 8-bit grey below which a pixel is 'never lit' border
    lit_percentile: float = 90.0    # per-pixel percentile over the sample: lumen can be dark in some frames
    erode_fraction: float = 0.02    # of the mask width: keeps the bright rim edge out of features
    full_frame_above: float = 0.985  # mask covering more than this is treated as no border at all


@dataclass(frozen=True)
class FovMask:
    mask: np.ndarray                # bool (H, W) at working resolution
    area_fraction: float
    bbox: tuple[int, int, int, int]  # x0, y0, x1, y1 (working pixels, exclusive end)
    full_frame: bool

    def to_json(self) -> dict[str, Any]:
        return {"area_fraction": round(self.area_fraction, 4), "bbox_work": list(self.bbox),
                "full_frame": self.full_frame, "shape": list(self.mask.shape)}


def _largest_component_filled(binary: np.ndarray) -> np.ndarray:
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary.astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros_like(binary, dtype=bool)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    comp = (labels == biggest).astype(np.uint8)
    # Fill holes (dark lumen, black text inside the image) via the outer contour.
    contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = np.zeros_like(comp)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    return filled.astype(bool)


def detect_fov(frames: list[np.ndarray], params: FovParams = FovParams()) -> FovMask:
    """Mask of pixels lit in most of the sampled frames, as one filled region."""
    if not frames:
        raise ValueError("FOV detection needs at least one frame")
    grey = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames[: params.sample_frames]])
    lit = np.percentile(grey, params.lit_percentile, axis=0) > params.border_level
    h, w = lit.shape
    if lit.mean() > params.full_frame_above:
        mask = np.ones((h, w), dtype=bool)
    else:
        mask = _largest_component_filled(lit)
        r = max(1, int(round(params.erode_fraction * w)))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        mask = cv2.erode(mask.astype(np.uint8), kernel).astype(bool)
        if mask.sum() < 0.05 * h * w:
            # Nearly all black: a dark opening sequence rather than a border; do not guess a shape.
            mask = np.ones((h, w), dtype=bool)
    ys, xs = np.nonzero(mask)
    bbox = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
    return FovMask(mask, float(mask.mean()), bbox, bool(mask.all()))


def fov_params_json(params: FovParams) -> dict[str, Any]:
    return asdict(params)


# Depth (Layer 3 and the depth protocol) keeps and scores every pixel the scope shows: only a thin rim
# (mixed and compression-ringing pixels at the edge of the view) is eroded, not the 2 % of the width
# that keeps features off the bright rim in Layer 1.
DEPTH_FOV_PARAMS = FovParams(erode_fraction=0.005)


def border_mask(frames: list[np.ndarray], params: FovParams = DEPTH_FOV_PARAMS,
                max_width: int | None = None) -> np.ndarray | None:
    """The field of view of frames that show a scope border, as a bool (H, W) mask at the frames' size,
    or None when they have none (the whole frame is image).

    It is `detect_fov` on the frames (downscaled to `max_width` first when they are wider), then two
    rules that hold for every scope's view and not for a dark region of a borderless image:
    - the view is convex (octagon, circle), so the mask is its convex hull: a lumen that is dark at the
      rim of the view in every sampled frame is image, not border;
    - a border cuts all four corners of the image: a mask that keeps any corner is the whole frame."""
    if not frames:
        raise ValueError("FOV detection needs at least one frame")
    h, w = frames[0].shape[:2]
    sample = frames[: params.sample_frames]
    if max_width is not None and w > max_width:
        size = (max_width, max(1, round(h * max_width / w)))
        sample = [cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in sample]
    fov = detect_fov(sample, params)
    if fov.full_frame:
        return None
    contours, _ = cv2.findContours(fov.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull = np.zeros(fov.mask.shape, np.uint8)
    cv2.fillConvexPoly(hull, cv2.convexHull(np.concatenate(contours)), 1)
    if fov.mask.shape != (h, w):
        hull = cv2.resize(hull.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) >= 0.5
    mask = hull.astype(bool)
    if mask[0, 0] or mask[0, -1] or mask[-1, 0] or mask[-1, -1] or mask.all():
        return None
    return mask
