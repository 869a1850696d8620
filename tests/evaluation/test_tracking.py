from __future__ import annotations

import pytest

from app.evaluation.tracking import appearances, evaluate_tracks, first_appearance, seeded_coverage


def _track(tid, frames, outside_last=False):
    fs = [{"frame": f, "box": list(b), "score": 1.0, "outside": False} for f, b in frames]
    if outside_last:
        fs[-1]["outside"] = True
    return {"id": tid, "frames": fs}


GT = {i: ([("a", (10, 10, 30, 30))] if i < 10 else []) + ([("b", (50, 50, 70, 70))] if 20 <= i < 30 else [])
      for i in range(40)}


def test_appearances_split_on_gaps():
    gt = {0: [("a", (0, 0, 1, 1))], 1: [("a", (0, 0, 1, 1))], 2: [], 5: [("a", (0, 0, 1, 1))]}
    assert appearances(gt, 1) == {"a": [[0, 1], [5]]}
    assert appearances(gt, 1, max_gap=4) == {"a": [[0, 1, 5]]}


def test_perfect_track_and_drifting_track():
    good = _track("g", [(i, (10, 10, 30, 30)) for i in range(10)])
    drifting = _track("d", [(i, (50, 50, 70, 70)) for i in range(20, 35)])  # 5 frames after b left
    rep = evaluate_tracks([good, drifting], GT)
    assert rep.tracked_frames == 25
    assert rep.mean_iou == pytest.approx(20 / 25)
    assert rep.outside_gt_fraction == pytest.approx(5 / 25)
    assert rep.drift_frames == 5
    assert rep.tracks_per_lesion == {"a": 1, "b": 1}
    assert rep.coverage == {"a": [1.0], "b": [1.0]}


def test_fragmentation_partial_boxes_and_outside_frames_ignored():
    half = (20, 10, 40, 30)  # IoU 1/3 with a's box
    t1 = _track(1, [(i, half) for i in range(0, 5)])
    t2 = _track(2, [(i, (10, 10, 30, 30)) for i in range(6, 11)], outside_last=True)
    rep = evaluate_tracks([t1, t2], GT)
    assert rep.tracked_frames == 9 and rep.tracks_per_lesion == {"a": 2}
    assert rep.mean_iou == pytest.approx((5 / 3 + 4) / 9)
    assert rep.coverage["a"] == [pytest.approx(9 / 10)]
    assert seeded_coverage(t2, GT, "a", list(range(10))) == pytest.approx(0.4)
    assert rep.drift_frames == 0 and rep.outside_gt_fraction == 0.0


def test_first_appearance_strict_and_of_a_minimum_length():
    # a two-frame glimpse at the edge, then the lesion in view for twelve frames
    gt = {f: [("a", (0, 0, 10, 10))] for f in [3, 4] + list(range(9, 21))}
    runs = appearances(gt, max_gap=3)["a"]
    assert first_appearance(runs) == [3, 4]  # the wording, strictly
    assert first_appearance(runs, 10) == list(range(9, 21))
    assert first_appearance(runs, 13) is None
