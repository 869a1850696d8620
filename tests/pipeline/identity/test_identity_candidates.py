import numpy as np
import pytest
from identity_helpers import make_track

from app.pipeline.identity import candidate_pairs, combine_assignments, node_coassignment, nodes_for_frames


def test_every_pair_once_in_id_order():
    tracks = [make_track(t, 100 * t, 100 * t + 20, lesion=t) for t in (5, 2, 9, 1)]
    pairs = candidate_pairs(tracks)
    assert [(c.a, c.b) for c in pairs] == [(1, 2), (1, 5), (1, 9), (2, 5), (2, 9), (5, 9)]


def test_co_visible_tracks_are_a_cannot_link_at_the_first_shared_frame():
    a = make_track(1, 0, 50, lesion=0)
    b = make_track(2, 40, 90, lesion=1)
    (c,) = candidate_pairs([a, b])
    assert c.cannot_link_frame == 40
    assert c.gap_frames == 0


def _with_boxes(track, box_of):
    track.boxes = np.array([box_of(int(f)) for f in track.frames], dtype=np.float64)
    return track


def test_co_visible_at_the_same_place_is_one_lesion_tracked_twice_not_a_cannot_link():
    # Two prompts on one lesion whose tracks run into each other's frames: same box (IoU ~0.8) there.
    a = _with_boxes(make_track(1, 0, 50, lesion=0), lambda f: (10 + f, 10, 40 + f, 40))
    b = _with_boxes(make_track(2, 40, 90, lesion=0), lambda f: (12 + f, 12, 42 + f, 42))
    (c,) = candidate_pairs([a, b])
    assert c.cannot_link_frame is None and c.gap_frames == 0
    # Two lesions side by side in the same frames stay a cannot-link, from the first frame they are apart.
    far = _with_boxes(make_track(3, 40, 90, lesion=1), lambda f: (10 + f, 10, 40 + f, 40) if f < 45
                      else (60 + f, 10, 90 + f, 40))
    (c,) = candidate_pairs([a, far])
    assert c.cannot_link_frame == 45
    far.boxes = None  # without boxes, co-visible is enough
    (c,) = candidate_pairs([a, far])
    assert c.cannot_link_frame == 40


def test_overlap_only_in_outside_frames_is_not_a_cannot_link():
    # b's tracked frames 40..49 overlap a, but a has lost the target there: not co-visible.
    a = make_track(1, 0, 50, lesion=0, outside=list(range(40, 50)))
    b = make_track(2, 40, 90, lesion=1)
    (c,) = candidate_pairs([a, b])
    assert c.cannot_link_frame is None


def test_gap_is_counted_in_registry_frames():
    a = make_track(1, 0, 10, lesion=0)
    b = make_track(2, 309, 320, lesion=0)
    (c,) = candidate_pairs([a, b], stride=2)
    assert c.gap_frames == 300 and c.gap_registry == 150


def test_node_coassignment_same_near_far_and_missing():
    same = node_coassignment(np.array([4, 4, 5]), np.array([5, 5]), hops=2)
    far = node_coassignment(np.array([4, 4, 5]), np.array([40, 41]), hops=2)
    edge = node_coassignment(np.array([10]), np.array([12]), hops=2)  # 2 hops: near
    beyond = node_coassignment(np.array([10]), np.array([13]), hops=2)  # 3 hops: no credit
    assert same == pytest.approx(1.0)
    assert far == pytest.approx(0.0)
    assert edge == pytest.approx(1.0) and beyond == pytest.approx(0.0)
    assert node_coassignment(np.array([-1, -1]), np.array([3]), hops=2) is None


def test_assignments_prefer_localization_and_drop_withdrawal_mapping_nodes():
    mapping = np.array([0, 0, 1, 2, 3, 4])
    localized = np.array([-1, 0, -1, -1, 1, -1])
    out = combine_assignments(mapping, localized, entry_nodes=3)
    assert out.tolist() == [0, 0, 1, 2, 1, -1]
    frames = np.array([0, 1, 8, 9, 11, 100])
    assert nodes_for_frames(frames, out, stride=2).tolist() == [0, 0, 1, 1, -1, -1]


def test_boxes_must_match_the_frames():
    a = make_track(1, 0, 10, lesion=0)
    with pytest.raises(ValueError, match="boxes and frames differ"):
        type(a)(track_id=1, frames=a.frames, outside=a.outside, views=a.views, boxes=np.zeros((9, 4)))
