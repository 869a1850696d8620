"""An oracle physician for Layer 2 corrections (evaluation only: it reads the ground truth).

Starting from the prompt box, it repeatedly finds the frame of the appearance with the lowest IoU,
adds a keyframe there with the ground-truth box, and lets the correction method fill the track again,
until every frame of the appearance has IoU >= `target` or the budget of keyframes is spent. The same
oracle drives three methods, so that they are compared on keyframes chosen the same way:

- `repropagate`: the project's re-propagation (app/pipeline/tracking/correct.py) with a tracker;
- `linear`: linear interpolation between keyframes, the last box held after the last one (CVAT's
  default);
- `hold`: each keyframe's box held still until the next keyframe.

A sequence is a list of frames at working size with, per frame, the ground-truth boxes that count as
the lesion (none where it is out of view); frame 0 is the prompt's."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.pipeline.tracking.correct import Keyframe, repropagate
from app.pipeline.tracking.prompts import Prompt
from app.pipeline.tracking.quality import QualityParams
from app.pipeline.tracking.track import Track, TrackFrame
from app.values import Box, box_iou

Boxes = dict[int, Box]  # frame -> the method's box (frames without one: no box claimed)


class ListFrames:
    """A FrameSource over frames already at working size (source size = working size)."""

    def __init__(self, frames: Sequence[np.ndarray]):
        self._frames = frames
        self.frame_count = len(frames)
        self.source_size = (frames[0].shape[1], frames[0].shape[0])

    def frames(self, start: int, stop: int, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        for i in range(max(start, 0), min(stop, self.frame_count), stride):
            yield i, self._frames[i]

    def backward(self, start: int, stop: int, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        for i in range(min(start, self.frame_count - 1), max(stop, -1), -stride):
            yield i, self._frames[i]


def _best_iou(box: Box | None, gt: Sequence[Box]) -> float:
    return max((box_iou(box, g) for g in gt), default=0.0) if box is not None else 0.0


def ious(boxes: Boxes, gt: Sequence[Sequence[Box]]) -> dict[int, float]:
    """Per frame where the lesion is in view: the IoU of the method's box with the best GT box."""
    return {k: _best_iou(boxes.get(k), g) for k, g in enumerate(gt) if g}


class Repropagation:
    """The project's method: a track from the prompt, corrected by keyframes through `repropagate`."""

    name = "repropagate"

    def __init__(self, tracker, frames: Sequence[np.ndarray]):
        self.tracker, self.source = tracker, ListFrames(frames)
        self.params = QualityParams()

    def start(self, prompt: Box) -> Boxes:
        seed = TrackFrame(0, prompt, 1.0, False, origin="prompt")
        self.track = Track(prompt=Prompt(0, prompt), frames=[seed], first=0, representative=0, last=0, quality={},
                           engine={}, source_size=self.source.source_size, work_size=self.source.source_size)
        self.keys = {0: Keyframe(0, prompt, "prompt")}
        return self._apply([0])

    def add(self, frame: int, box: Box) -> Boxes:
        self.keys[frame] = Keyframe(frame, box)
        return self._apply([frame])

    def _apply(self, changed: list[int]) -> Boxes:
        self.track = repropagate(self.source, self.tracker, self.track, [self.keys[k] for k in sorted(self.keys)],
                                 changed, quality_params=self.params)
        return {f.frame: f.box for f in self.track.frames if not f.outside}


class Interpolation:
    """CVAT's default: boxes linearly interpolated between keyframes, the last keyframe's box held after."""

    name = "linear"

    def __init__(self, n_frames: int):
        self.n = n_frames

    def start(self, prompt: Box) -> Boxes:
        self.keys = {0: prompt}
        return self._boxes()

    def add(self, frame: int, box: Box) -> Boxes:
        self.keys[frame] = box
        return self._boxes()

    def _boxes(self) -> Boxes:
        keys = sorted(self.keys)
        out: Boxes = {}
        for k in range(keys[0], self.n):
            after = next((j for j in keys if j >= k), None)
            before = max(j for j in keys if j <= k)
            if after is None or after == before:
                out[k] = self.keys[before]
            else:
                w = (k - before) / (after - before)
                out[k] = tuple((1 - w) * a + w * b for a, b in zip(self.keys[before], self.keys[after], strict=True))
        return out


class HoldStill(Interpolation):
    """Each keyframe's box held still until the next keyframe."""

    name = "hold"

    def _boxes(self) -> Boxes:
        keys = sorted(self.keys)
        return {k: self.keys[max(j for j in keys if j <= k)] for k in range(keys[0], self.n)}


@dataclass
class OracleRun:
    keyframes_needed: int | None  # keyframes added until every frame reached the target; None: budget spent
    visible: int  # frames of the appearance where the lesion is in view
    mean_iou_after: dict[int, float] = field(default_factory=dict)  # keyframes added -> mean IoU
    min_iou: float = 0.0  # the worst frame at the end


def run_oracle(method, gt: Sequence[Sequence[Box]], budget: int = 20, target: float = 0.5,
               report: Sequence[int] = (0, 1, 2, 4)) -> OracleRun:
    """The oracle physician on one appearance (gt[0][0] is the prompt); `method` has start/add."""
    boxes = method.start(tuple(gt[0][0]))
    per = ious(boxes, gt)
    run = OracleRun(None, len(per))
    added = 0
    run.mean_iou_after[0] = float(np.mean(list(per.values())))
    while True:
        worst = min(per, key=lambda k: (per[k], k))
        if per[worst] >= target:
            run.keyframes_needed = added
            break
        if added >= budget:
            break
        boxes = method.add(worst, tuple(max(gt[worst], key=lambda g: box_iou(boxes.get(worst) or g, g))))
        per = ious(boxes, gt)
        added += 1
        if added in report:
            run.mean_iou_after[added] = float(np.mean(list(per.values())))
    for k in report:  # reached the target before: the figure stays what it was then
        run.mean_iou_after.setdefault(k, float(np.mean(list(per.values()))))
    run.min_iou = float(min(per.values()))
    return run


def methods(tracker, frames: Sequence[np.ndarray]) -> dict[str, Callable[[], object]]:
    """The three methods, each made fresh per appearance."""
    return {"repropagate": lambda: Repropagation(tracker, frames),
            "linear": lambda: Interpolation(len(frames)),
            "hold": lambda: HoldStill(len(frames))}
