"""Shape cue of a track: the solidity of its lesion mask (area / convex-hull area), median over views.

Colour cannot tell apart two lesions of one colour, but their outlines differ: a pedunculated polyp
(head on a stalk) gives a concave outline, a sessile dome a convex one, and solidity does not depend
on the apparent size (distance to the camera). One view can be cut by a fold or the frame edge, so a
track's value is the median over its views."""

from __future__ import annotations

import cv2
import numpy as np

from app.pipeline.identity.types import TrackView


def solidity(mask: np.ndarray) -> float | None:
    """Area / convex-hull area of the largest connected outline of `mask`; None for an empty mask."""
    m = np.ascontiguousarray(np.asarray(mask, dtype=np.uint8))
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    hull = float(cv2.contourArea(cv2.convexHull(c)))
    if hull <= 0:
        return None
    return float(np.clip(cv2.contourArea(c) / hull, 0.0, 1.0))


def whole_outline_values(solidities: np.ndarray, cut: np.ndarray | None) -> np.ndarray:
    """The views' solidities (nan: empty mask) over those whose outline is whole, over all of them if
    none is, empty masks left out. A track entering or leaving the frame has most of its large views
    cut, and their straight cut edge would outvote the whole outlines (app.synth seed 101: one polyp's
    two tracks 0.948 against 0.845 with the cut views, 0.906 against 0.845 without)."""
    vals = np.asarray(solidities, dtype=np.float64)
    if cut is not None and vals.size:
        whole = ~np.asarray(cut, dtype=bool)
        if whole.any():
            vals = vals[whole]
    return vals[np.isfinite(vals)]


def whole_outline_median(solidities: np.ndarray, cut: np.ndarray | None) -> float | None:
    """Median of `whole_outline_values` (a fold is outvoted by the median); None without a value."""
    vals = whole_outline_values(solidities, cut)
    return float(np.median(vals)) if vals.size else None


def whole_outline_spread(solidities: np.ndarray, cut: np.ndarray | None) -> float:
    """Median absolute deviation of `whole_outline_values` (0 for fewer than two): how far the track's
    own views disagree about its outline, i.e. how noisy its masks are. A tracker mask that regrows
    after an occlusion is ragged (app.synth seed 79 at realistic speed: one sessile polyp's track read
    0.61-0.98 over its four whole views, median 0.80, where its other tracks read 0.95-0.97)."""
    vals = whole_outline_values(solidities, cut)
    if vals.size < 2:
        return 0.0
    return float(np.median(np.abs(vals - np.median(vals))))


def track_solidity(views: list[TrackView], min_pixels: int) -> float | None:
    """`whole_outline_median` over the views whose mask has at least `min_pixels` pixels (None if none
    has)."""
    big = [v for v in views if int(np.count_nonzero(v.mask)) >= min_pixels]
    vals = np.array([np.nan if (s := solidity(v.mask)) is None else s for v in big], dtype=np.float64)
    return whole_outline_median(vals, np.array([bool(v.cut) for v in big], dtype=bool))


def shape_agreement(sa: float | None, sb: float | None, tolerance: float, limit: float,
                    noise: float = 0.0) -> float | None:
    """1 when the two solidities differ by at most `tolerance`, falling linearly to 0 at `limit`; the
    difference is first reduced by `noise` (what the two tracks' own views already disagree by): a
    difference no larger than the scatter of noisy masks says nothing about the outline."""
    if sa is None or sb is None:
        return None
    d = max(0.0, abs(sa - sb) - max(noise, 0.0))
    return float(np.clip((limit - d) / max(limit - tolerance, 1e-9), 0.0, 1.0))
