"""The oracle physician: keyframes at the worst frame with the GT box, until every frame has IoU >= 0.5,
the same for re-propagation, linear interpolation and a box held still."""

from __future__ import annotations

import numpy as np

from app.evaluation.correction import HoldStill, Interpolation, Repropagation, run_oracle
from app.values import MaskletFrame

N = 40


def _gt(k):  # a box gliding 3 px a frame to the right
    return [(10.0 + 3 * k, 20.0, 40.0 + 3 * k, 50.0)]


class Follower:
    """Moves its box 3 px a frame in the direction it runs, as the lesion does (a perfect tracker)."""

    name, version, work_width = "follower", "1", 200

    def propagate(self, frames, box, direction):
        step = 3 if direction == "forward" else -3
        for i, _ in enumerate(frames):
            yield MaskletFrame((box[0] + step * i, box[1], box[2] + step * i, box[3]), None, 0.9)


def test_the_oracle_needs_no_keyframe_for_a_tracker_that_follows_and_some_for_the_baselines():
    frames = [np.zeros((80, 200, 3), np.uint8) for _ in range(N)]
    gt = [_gt(k) for k in range(N)]
    follow = run_oracle(Repropagation(Follower(), frames), gt)
    assert follow.keyframes_needed == 0 and follow.min_iou > 0.99 and follow.visible == N
    linear = run_oracle(Interpolation(N), gt)
    hold = run_oracle(HoldStill(N), gt, budget=30)
    # ties at IoU 0 go to the earliest frame: each keyframe reaches a little further along the glide
    assert 0 < linear.keyframes_needed < hold.keyframes_needed and linear.min_iou > 0.5
    assert hold.mean_iou_after[0] < hold.mean_iou_after[1] < hold.mean_iou_after[4]


def test_the_budget_is_reported_when_spent():
    gt = [_gt(k) for k in range(N)]
    run = run_oracle(HoldStill(N), gt, budget=2)
    assert run.keyframes_needed is None and run.min_iou < 0.5 and set(run.mean_iou_after) == {0, 1, 2, 4}
