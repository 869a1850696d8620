"""Value types the engines and the pipeline exchange: boxes, what a tracker says about a frame, what
a depth engine hands back for an interval. Neither side owns them, so engines import nothing from the
pipeline to speak its language.

Plain numpy + dataclasses: the workers, the CLI, benchmarks and tests share them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

Box = tuple[float, float, float, float]


def box_iou(a: Box, b: Box) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


@dataclass
class MaskletFrame:
    """What a tracker says about one frame, in the pixels of the frames it was given."""

    box: Box
    mask: np.ndarray | None
    score: float
    lost: bool = False  # the track ends here: nothing follows this frame
    reason: str | None = None  # why it was lost (out_of_view, appearance, flow, washed, ...)
    # The track goes on, but the lesion is not confidently seen in this frame (bridged between frames
    # where it is): no box is claimed for it, and `box` is only where the tracker looked.
    missing: bool = False



@dataclass
class DepthResult:
    """One engine run over the frames of an interval (in the order given).

    depths[i]      (h, w) float32 z-depth along the optical axis of frame i, at the engine's working
                   resolution (h, w); relative units, 0 where the engine has no estimate, NaN
                   outside the scope's field of view (`DepthEngine.reconstruct` applies that rule
                   for every engine, see fov_depth.py).
    confidence[i]  (h, w) float32 in [0, 1], 0 where depth is invalid (and outside the view).
    poses[i]       (4, 4) float64 camera-i -> reference-camera transform (reference = frames[ref]);
                   None where the engine could not place the frame.
    intrinsics     (3, 3) K at the working resolution (the source K scaled by `work_scale`).
    work_scale     working width / source width.
    """

    depths: list[np.ndarray]
    confidence: list[np.ndarray]
    poses: list[np.ndarray | None]
    intrinsics: np.ndarray
    work_scale: float
    ref: int = 0
    engine: dict[str, str] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def depth_at(self, i: int, size: tuple[int, int]) -> np.ndarray:
        """Frame i's depth resized to (width, height), e.g. back to the source frame size.

        NaN (outside the field of view) does not bleed into the view: each output pixel interpolates
        its finite neighbours only, and is NaN where it has none."""
        import cv2

        d = self.depths[i]
        bad = ~np.isfinite(d)
        if not bad.any():
            return cv2.resize(d, size, interpolation=cv2.INTER_LINEAR).astype(np.float32)
        num = cv2.resize(np.where(bad, 0, d).astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
        den = cv2.resize((~bad).astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 1e-3, num / den, np.nan).astype(np.float32)
