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


def track_solidity(views: list[TrackView], min_pixels: int) -> float | None:
    """Median solidity over the views whose mask has at least `min_pixels` pixels (None if none has),
    leaving out those whose outline is cut by the frame edge (TrackView.cut) unless all are."""
    big = [v for v in views if int(np.count_nonzero(v.mask)) >= min_pixels]
    big = [v for v in big if not v.cut] or big
    vals = [s for v in big for s in [solidity(v.mask)] if s is not None]
    return float(np.median(vals)) if vals else None


def shape_agreement(sa: float | None, sb: float | None, tolerance: float, limit: float) -> float | None:
    """1 when the two solidities differ by at most `tolerance`, falling linearly to 0 at `limit`."""
    if sa is None or sb is None:
        return None
    d = abs(sa - sb)
    return float(np.clip((limit - d) / max(limit - tolerance, 1e-9), 0.0, 1.0))
