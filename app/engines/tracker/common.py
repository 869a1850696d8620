"""Shared tracker plumbing: a streaming form of Tracker.propagate.

A streaming tracker consumes frames lazily and yields one MaskletFrame per frame consumed, in order,
the first for the prompt frame; the last one it yields may be `lost=True`, and nothing follows it. The
caller can therefore stop decoding the moment the target is gone."""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Iterable, Iterator

import numpy as np

from app.engines.base import Tracker
from app.pipeline.tracking import MaskletFrame

Box = tuple[float, float, float, float]


class StreamingTracker(Tracker):
    work_width: int = 320  # frames are decoded at this width for the tracker

    @abstractmethod
    def propagate_iter(self, frames: Iterable[np.ndarray], prompt_box: Box,
                       direction: str) -> Iterator[MaskletFrame]:
        """frames[0] is the prompt frame; `direction` only labels the run (frames come in order)."""

    def propagate(self, frames: list[np.ndarray], prompt_box: Box, direction: str) -> list[MaskletFrame]:
        return list(self.propagate_iter(frames, prompt_box, direction))


def mask_box(mask: np.ndarray) -> Box | None:
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return None
    return (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))


def clip_box(box: Box, width: int, height: int) -> Box:
    x0, y0, x1, y1 = box
    return (min(max(x0, 0.0), width), min(max(y0, 0.0), height), min(max(x1, 0.0), width),
            min(max(y1, 0.0), height))


def box_iou(a: Box, b: Box) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0
