"""The real-footage harness of bench_tracking.py on a tiny set made here (the real set never enters a
test: its frames may not be redistributed)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import bench_tracking  # noqa: E402
import real_devset  # noqa: E402

from tests.engines.tracker.tracker_scene import render_blob  # noqa: E402


def test_region_boxes_keep_each_polyp_and_drop_label_specks():
    mask = np.zeros((50, 80), bool)
    mask[10:30, 5:25] = True  # the larger polyp
    mask[20:30, 50:60] = True  # a second one
    mask[45, 70] = True  # a speck of label noise
    assert real_devset.region_boxes(mask) == [[5, 10, 25, 30], [50, 20, 60, 30]]
    assert real_devset.region_boxes(np.zeros((5, 5), bool)) == []


def _tiny_set(root: Path) -> None:
    frames, boxes = render_blob(n=8, size=(384, 288), speed=4.0)
    seq = root / "seq01"
    seq.mkdir(parents=True)
    entries = []
    for i, rgb in enumerate(frames):
        cv2.imwrite(str(seq / f"{i + 1:03d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        entries.append({"n": i + 1, "image": f"seq01/{i + 1:03d}.png", "boxes": [list(boxes[i])]})
    (root / "manifest.json").write_text(json.dumps({"sequences": [{"name": "seq01", "frames": entries}]}))


def test_every_tracker_is_scored_on_the_frames_after_the_prompt(tmp_path):
    _tiny_set(tmp_path)
    sequences = bench_tracking.load_real_set(tmp_path, 320)
    name, frames, gt = sequences[0]
    assert frames[0].shape[1] == 320 and abs(gt[0][0][2] - gt[0][0][0] - 49 * 320 / 384) < 1
    still = bench_tracking.run_real_sequence(bench_tracking.HeldStill(), frames, gt)
    assert len(still["ious"]) == 7 and still["ious"][0] > still["ious"][-1] and still["ended_at"] is None
    stock = bench_tracking.run_real_sequence(bench_tracking.StockTracker("mil"), frames, gt)
    assert np.mean(stock["ious"]) > np.mean(still["ious"])


def test_a_track_that_ends_scores_zero_on_the_rest():
    class EndsAtOnce:
        def propagate_iter(self, frames, box, direction):
            from app.values import MaskletFrame

            yield MaskletFrame(box, None, 1.0)
            yield MaskletFrame(box, None, 0.0, True, "appearance")

    frames = [np.zeros((10, 10, 3), np.uint8)] * 4
    gt = [[[1, 1, 5, 5]]] * 4
    r = bench_tracking.run_real_sequence(EndsAtOnce(), frames, gt)
    assert r == {"ious": [0.0, 0.0, 0.0], "wrong": [False] * 3, "ended_at": 1, "reason": "appearance", "missing": 0}


def test_wrong_boxes_count_where_the_lesion_is_out_of_view_and_missing_frames_claim_none():
    from app.values import MaskletFrame

    class Scripted:
        def propagate_iter(self, frames, box, direction):
            yield MaskletFrame(box, None, 1.0)
            yield MaskletFrame(box, None, 0.8)  # on the lesion
            yield MaskletFrame((30, 30, 40, 40), None, 0.8)  # on other tissue
            yield MaskletFrame(box, None, 0.0, missing=True)  # not claimed
            yield MaskletFrame(box, None, 0.8)  # the lesion has left: any box is wrong

    frames = [np.zeros((50, 50, 3), np.uint8)] * 5
    gt = [[[1, 1, 5, 5]]] * 4 + [[]]
    r = bench_tracking.run_real_sequence(Scripted(), frames, gt)
    assert r["ious"] == [1.0, 0.0, 0.0] and r["wrong"] == [False, True, False, True] and r["missing"] == 1
    assert bench_tracking._summary({"x": r})["wrong_box_rate"] == 0.5


def test_the_kumc_set_is_one_case_per_lesion_prompted_on_its_first_box(tmp_path):
    frames, boxes = render_blob(n=4, size=(560, 480))
    entries = []
    for i, rgb in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"{i:03d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        entries.append({"image": f"{i:03d}.png", "boxes": {"A": list(boxes[i]), "B": [0, 0, 20, 20] if i < 2 else None}})
    (tmp_path / "manifest.json").write_text(json.dumps({"lesions": ["A", "B"], "frames": entries}))
    cases = bench_tracking.load_kumc_set(tmp_path, 280)
    assert [c[0] for c in cases] == ["lesion A", "lesion B"]
    _, b_frames, b_gt = cases[1]
    assert len(b_frames) == 4 and b_gt[0] == [[0, 0, 10, 10]] and b_gt[2] == [] and b_frames[0].shape[1] == 280


def test_the_one_frame_late_reference_scores_each_gt_box_against_the_next():
    gt = [[[0, 0, 10, 10]], [[5, 0, 15, 10]], [[5, 0, 15, 10], [40, 40, 50, 50]]]
    assert bench_tracking.one_frame_late(gt) == [50 / 150, 1.0]
