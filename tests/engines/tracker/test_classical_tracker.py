from __future__ import annotations

import numpy as np
import pytest
from tracker_scene import render_blob

from app.engines.tracker.classical import ClassicalParams, ClassicalTracker
from app.engines.tracker.common import box_iou
from app.values import MaskletFrame


def _run(frames, box, **params):
    return ClassicalTracker(ClassicalParams(**params) if params else None).propagate(frames, box, "forward")


def test_follows_a_moving_textured_blob():
    frames, boxes = render_blob(n=30)
    out = _run(frames, boxes[0])
    assert len(out) == 30 and not any(o.lost for o in out)
    assert all(isinstance(o, MaskletFrame) for o in out)
    ious = [box_iou(o.box, boxes[i]) for i, o in enumerate(out)]
    assert np.mean(ious) > 0.8 and min(ious) > 0.6
    assert all(o.mask is not None and o.mask.shape == frames[0].shape[:2] for o in out)
    # the mask sits on the blob, not on the wall
    cx = [(np.nonzero(o.mask)[1].mean()) for o in out]
    truth = [(boxes[i][0] + boxes[i][2]) / 2 for i in range(30)]
    assert np.max(np.abs(np.array(cx) - truth)) < 6


def test_ends_when_the_lesion_leaves_the_view():
    frames, boxes = render_blob(n=60, start_x=200, speed=4.0)  # exits the right edge near frame 36
    out = _run(frames, boxes[0])
    assert out[-1].lost and out[-1].reason == "out_of_view"
    tracked = [i for i, o in enumerate(out) if not o.lost]
    assert all(i in boxes for i in tracked), "no frame tracked after the blob left the view"
    assert len(tracked) >= 0.8 * len(boxes)


def test_ends_on_occlusion_instead_of_sliding_onto_the_wall():
    frames, boxes = render_blob(n=30, occlude_from=15)
    out = _run(frames, boxes[0])
    assert out[-1].lost
    assert len(out) <= 17  # frames 0..14 tracked, ended at the first occluded frames (patience 2)
    assert all(not o.lost for o in out[:14])


def test_ends_when_washed_out():
    frames, boxes = render_blob(n=30, wash_from=10)
    out = _run(frames, boxes[0])
    assert out[-1].lost and out[-1].reason in {"washed_out", "flow_inconsistent", "appearance"}
    assert len(out) == 11


def test_backward_is_just_reverse_order_and_empty_box_is_lost():
    frames, boxes = render_blob(n=20)
    out = ClassicalTracker().propagate(frames[::-1], boxes[19], "backward")
    assert len(out) == 20 and box_iou(out[-1].box, boxes[0]) > 0.6
    assert _run(frames, (5, 5, 5.5, 40))[0].lost


def test_params_are_reported():
    info = ClassicalTracker(ClassicalParams(patience=3)).info()
    assert info["name"] == "classical" and info["params"]["patience"] == 3


@pytest.mark.parametrize("patience", [1, 3])
def test_one_bad_frame_is_tolerated_only_with_patience(patience):
    frames, boxes = render_blob(n=20)
    frames[8] = np.full_like(frames[8], 250)  # one flash
    out = _run(frames, boxes[0], patience=patience)
    if patience == 1:
        assert len(out) == 9 and out[-1].lost
    else:
        assert len(out) == 20 and not out[-1].lost


def test_a_lesion_sliding_in_at_the_edge_is_followed_as_it_grows():
    frames, boxes = render_blob(n=30, start_x=-16, speed=3.0)  # 9 px of the blob visible at first
    out = _run(frames, boxes[0])
    assert len(out) == 30 and not out[-1].lost
    ious = [box_iou(o.box, boxes[i]) for i, o in enumerate(out)]
    assert np.mean(ious) > 0.8 and ious[10] > 0.7


def test_runs_repeat_exactly():
    # GrabCut's k-means draws from OpenCV's global RNG; the tracker seeds it so a rerun is identical
    frames, boxes = render_blob(n=12)
    a, b = _run(frames, boxes[0]), _run(frames, boxes[0])
    assert [o.box for o in a] == [o.box for o in b]
    assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a, b, strict=True))


def test_a_small_target_that_vanishes_ends_without_carried_frames():
    # frames tolerated in the patience window are dropped when the lesion never comes back:
    # nothing is tracked after it disappeared
    frames, boxes = render_blob(n=30, radius=8, occlude_from=15)
    out = _run(frames, boxes[0])
    assert out[-1].lost
    tracked = [i for i, o in enumerate(out) if not o.lost]
    assert tracked and all(i in boxes for i in tracked)
    assert len(out) <= 20


def test_haze_over_the_whole_view_does_not_end_the_track():
    # fluid or fog desaturates and brightens lesion and wall alike for a dozen frames: the appearance
    # check reads saturation relative to the view, and the flow sees level-matched crops
    frames, boxes = render_blob(n=30)
    hazy = [(f * 0.45 + 110).astype(np.uint8) if 10 <= i < 22 else f for i, f in enumerate(frames)]
    out = _run(hazy, boxes[0])
    assert len(out) == 30 and not any(o.lost for o in out)
    assert np.mean([box_iou(o.box, boxes[i]) for i, o in enumerate(out)]) > 0.8


def test_a_lesion_dimming_as_it_recedes_keeps_its_mask():
    # far down the lumen the lesion gets darker than the prompt frame's "dark" level: that level
    # follows the lesion's own brightness instead of ending the track as too small
    frames, boxes = render_blob(n=30)
    dim = [(f * (1.0 - 0.88 * i / 29)).astype(np.uint8) for i, f in enumerate(frames)]
    out = _run(dim, boxes[0])
    assert len(out) == 30 and not out[-1].lost
    assert box_iou(out[-1].box, boxes[29]) > 0.8


def test_a_prompt_of_a_few_pixels_is_recorded_but_not_propagated():
    # a lesion a few pixels across far down the lumen has nothing to follow; carried on, its masklet
    # would settle on whatever speck of wall is nearest
    frames, boxes = render_blob(n=10, radius=3)
    x0, y0 = boxes[0][:2]
    out = _run(frames, (x0, y0, x0 + 3, y0 + 8))  # 24 px: its inscribed ellipse would pass min_area_px
    assert len(out) == 2 and not out[0].lost
    assert out[1].lost and out[1].reason == "too_small"
