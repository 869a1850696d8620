"""Shared tracker plumbing: a streaming form of Tracker.propagate.

A streaming tracker consumes frames lazily and yields one MaskletFrame per frame consumed, in order,
the first for the prompt frame; the last one it yields may be `lost=True`, and nothing follows it. The
caller can therefore stop decoding the moment the target is gone."""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Iterable, Iterator

import numpy as np

from app.engines.base import Tracker
from app.values import Box, MaskletFrame, box_iou  # noqa: F401 (re-exported)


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


