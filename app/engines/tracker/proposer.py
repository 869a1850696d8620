"""OpenCV's stock box trackers, as the classical tracker's re-acquisition proposer and as the baselines
of `bench_tracking.py real`.

A stock tracker follows well through what the flow cannot carry (a jump between frames, a blurred or
smeared frame) and never knows when to stop; the classical tracker asks it for a box only where its own
flow step fails, and judges that box itself. CSRT needs the contrib build of OpenCV; MIL is in every
build and stands in where CSRT is missing.

CSRT repeats itself exactly on the same frames, whatever cv2's global RNG holds. MIL does not: its
random features come from a generator that cv2.setRNGSeed does not reach (two runs with the same seed
differ), so where MIL stands in, a track that needed a proposal is not reproducible. The contrib
build is a dependency for that reason too."""

from __future__ import annotations

import cv2
import numpy as np

from app.values import Box

STOCK = ("csrt", "mil")


def stock_available(kind: str) -> bool:
    return {"csrt": hasattr(cv2, "TrackerCSRT"), "mil": hasattr(cv2, "TrackerMIL")}.get(kind, False)


def resolve(kind: str) -> str:
    """The stock tracker that will run for `kind` on this OpenCV build."""
    if kind not in STOCK:
        raise ValueError(f"unknown box proposer {kind!r} (one of {', '.join(STOCK)})")
    return kind if stock_available(kind) else "mil"


class BoxProposer:
    """One stock tracker started on (rgb, box); update(rgb) gives its box in the next frame, or None
    where it reports failure."""

    def __init__(self, kind: str, rgb: np.ndarray, box: Box):
        self.kind = resolve(kind)
        self._tracker = cv2.TrackerCSRT.create() if self.kind == "csrt" else cv2.TrackerMIL.create()
        x0, y0, x1, y1 = box
        self._tracker.init(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           (int(round(x0)), int(round(y0)), max(1, int(round(x1 - x0))), max(1, int(round(y1 - y0)))))

    def update(self, rgb: np.ndarray) -> Box | None:
        ok, (x, y, w, h) = self._tracker.update(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok or w < 1 or h < 1:
            return None
        return (float(x), float(y), float(x + w), float(y + h))
