"""Auto-merge needs place agreement, not appearance alone: node co-assignment robust to stray
frames, a pair without node evidence merged only across a short gap, and the size-at-node veto."""

import numpy as np
import pytest
from identity_helpers import make_track

from app.engines.embedder.classical import ClassicalEmbedder
from app.pipeline.identity import IdentityParams, node_coassignment, propose, score_tracks
from app.pipeline.identity.candidates import node_sizes, size_ratio


def test_a_short_track_near_a_long_tracks_stray_frames_is_not_co_assigned():
    # The long track sits at nodes 6-8 with a few mislocalized frames at 2; the short one lies at 2.
    long_track = np.array([6] * 50 + [7] * 20 + [8] * 20 + [2] * 10)
    short_track = np.array([2] * 30)
    node = node_coassignment(long_track, short_track, hops=1)
    assert node == pytest.approx(0.1)  # the mean of the two directions would say 0.55: not apart
    assert node < IdentityParams().node_merge_min
    assert node_coassignment(np.array([6] * 50 + [7] * 20), np.array([7] * 30), hops=1) == pytest.approx(1.0)


def test_one_stray_frame_does_not_make_its_neighbourhood_the_tracks_place():
    a = np.array([2] * 30 + [3] * 14 + [11])  # 1 of 45 frames at node 11
    b = np.array([11] * 50 + [12] * 20)
    assert node_coassignment(a, b, hops=1) == pytest.approx(1 / 45)
    assert node_coassignment(a, b, hops=1, support_share=0.05) == pytest.approx(0.0)
    # Spread over more nodes than 1 / share: no node reaches the share, the most frequent still count.
    spread = np.arange(40)
    assert node_coassignment(spread, np.array([39] * 5), hops=1, support_share=0.05) == pytest.approx(2 / 40)


def test_without_node_evidence_only_a_restarted_track_auto_merges():
    p = IdentityParams()
    assert propose(0.8, None, p, node=None, gap_registry=p.fragment_gap)[0] == "auto-merge"
    proposal, reason = propose(0.8, None, p, node=None, gap_registry=p.fragment_gap + 1)
    assert proposal == "review" and "placed one of them nowhere" in reason
    assert propose(0.8, None, p, node=None, gap_registry=None)[0] == "review"
    assert propose(0.2, None, p, node=None, gap_registry=500)[0] == "reject"


def test_two_hops_away_gets_no_credit():
    # A Layer 2 track pair of two lesions 126 mm apart (app.synth seed 31): most of b lies two hops
    # from a. Half credit at two hops made this 0.64 and an auto-merge.
    p = IdentityParams()
    a = np.array([7] * 15 + [8] * 10)
    b = np.array([5] * 30 + [6] * 12)
    assert node_coassignment(a, b, hops=p.node_hops, support_share=p.node_support_share) == pytest.approx(12 / 42)
    emb = ClassicalEmbedder()
    ta = make_track(1, 0, 25, lesion=0, nodes=list(a))
    tb = make_track(2, 1000, 1042, lesion=0, nodes=list(b), view_offset=5)
    (pair,) = score_tracks([ta, tb], emb, p, verifier=emb)
    assert pair.score >= p.merge_threshold
    assert pair.proposal == "review" and "places them apart" in pair.reason


def with_boxes(track, side):
    n = track.frames.size
    track.boxes = np.tile([10.0, 10.0, 10.0 + side, 10.0 + side], (n, 1))
    return track


def test_size_at_a_shared_node_uses_the_best_agreeing_node():
    a = with_boxes(make_track(1, 0, 20, lesion=0, nodes=[3] * 10 + [4] * 10), 20.0)
    a.boxes[10:, 2:] = 10.0 + 60.0  # at node 4 the lesion looks 60 px
    b = with_boxes(make_track(2, 500, 520, lesion=0, nodes=[4] * 10 + [3] * 10), 22.0)
    sa, sb = node_sizes(a), node_sizes(b)
    assert sa == {3: pytest.approx(20.0), 4: pytest.approx(60.0)}
    assert size_ratio(sa, sb) == pytest.approx(1.1)
    assert size_ratio(sa, {9: 20.0}) is None
    assert node_sizes(make_track(3, 0, 5, lesion=0, nodes=3)) == {}  # no boxes: no size evidence


def test_same_look_same_place_but_different_size_from_there_goes_to_review():
    emb = ClassicalEmbedder()
    params = IdentityParams()

    def pair(side_b):
        a = with_boxes(make_track(1, 0, 40, lesion=0, nodes=3), 20.0)
        b = with_boxes(make_track(2, 1000, 1040, lesion=0, nodes=3, view_offset=5), side_b)
        (p,) = score_tracks([a, b], emb, params, verifier=emb)
        return p

    same = pair(24.0)
    assert same.proposal == "auto-merge" and same.components["size_ratio"] == pytest.approx(1.2)
    far = pair(100.0)  # one lesion looks 5x the other from the same node: two lesions
    assert far.score == pytest.approx(same.score)  # the score is unchanged; only the proposal is gated
    assert far.proposal == "review" and "size" in far.reason


def test_a_track_is_placed_where_the_lesion_looked_large_not_where_it_was_seen_from_afar():
    """At realistic speed a lesion is seen for hundreds of frames while the camera travels
    60-75 mm towards it, and Layer 1 places the camera: the insertion track's frames spread over most of
    the map, and the min-direction node share with the lesion's close-up withdrawal track was 0.25
    (app.synth seed 71, vetoed). Its place is read where it looked at least near_share of its largest."""
    from app.pipeline.identity.candidates import near_nodes

    p = IdentityParams()
    emb = ClassicalEmbedder()
    approach = make_track(1, 0, 300, lesion=0, nodes=[n for n in range(10) for _ in range(30)])
    side = 300.0 / np.linspace(70.0, 5.0, 300)  # apparent size ~ 1 / distance as the camera closes in
    approach.boxes = np.stack([np.full(300, 10.0), np.full(300, 10.0), 10 + side, 10 + side], axis=1)
    close = with_boxes(make_track(2, 900, 930, lesion=0, nodes=[9] * 15 + [8] * 15, view_offset=5), 55.0)
    elsewhere = with_boxes(make_track(3, 1000, 1030, lesion=0, nodes=[2] * 15 + [3] * 15, view_offset=3), 55.0)
    assert set(near_nodes(approach, p.near_share).tolist()) == {9}
    all_frames = node_coassignment(approach.nodes, close.nodes, p.node_hops, p.node_support_share)
    assert all_frames == pytest.approx(0.3)  # what the node component was before: a veto
    pairs = {(q.a, q.b): q for q in score_tracks([approach, close, elsewhere], emb, p, verifier=emb)}
    assert pairs[(1, 2)].components["node"] == pytest.approx(1.0)
    assert pairs[(1, 2)].proposal == "auto-merge"
    # A lesion seen close up at nodes 2-3 is not where the approaching camera passed on its way.
    assert pairs[(1, 3)].components["node"] == pytest.approx(0.0)
    assert pairs[(1, 3)].proposal == "review" and "places them apart" in pairs[(1, 3)].reason
    # Without boxes every visible frame counts, as before.
    assert near_nodes(make_track(4, 0, 5, lesion=0, nodes=[1, 2, 3, -1, 4]), p.near_share).tolist() == [1, 2, 3, -1, 4]


def test_place_and_time_alone_do_not_auto_merge_two_lesions_that_do_not_look_alike():
    """Seen on app.synth seed 41, fast speed, GT tracks: two lesions of colour similarity 0.41 at
    one Layer 1 node, 57 frames apart, scored 0.353 on node and temporal terms alone and auto-merged at
    merge threshold 0.35. Appearance 0 sends the pair to review at any threshold."""
    p = IdentityParams(merge_threshold=0.35)
    proposal, reason = propose(0.353, None, p, node=1.0, gap_registry=57, appearance=0.0)
    assert proposal == "review" and "do not look alike" in reason
    assert propose(0.353, None, p, node=1.0, gap_registry=57, appearance=0.05)[0] == "auto-merge"
    assert propose(0.2, None, p, node=1.0, gap_registry=57, appearance=0.0)[0] == "reject"
    # end to end: two differently coloured lesions at one node, a short gap apart
    emb = ClassicalEmbedder()
    a = make_track(1, 0, 30, lesion=0, nodes=4)
    b = make_track(2, 40, 70, lesion=3, nodes=4)
    (pair,) = score_tracks([a, b], emb, p, verifier=emb)
    assert pair.components["appearance"] == 0.0 and pair.score >= p.merge_threshold
    assert pair.proposal == "review"
