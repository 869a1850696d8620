"""Shape cue (mask solidity) and the node veto: look-alike colours with different outlines or places."""

import numpy as np

from app.pipeline.identity import IdentityParams, propose
from app.pipeline.identity.shape import shape_agreement, solidity, track_solidity
from app.pipeline.identity.types import TrackView


def disc(size=64, r=20):
    yy, xx = np.mgrid[:size, :size]
    return (xx - size / 2) ** 2 + (yy - size / 2) ** 2 <= r * r


def head_on_stalk(size=64):
    """A pedunculated outline: a round head with a thin stalk below it (concave)."""
    yy, xx = np.mgrid[:size, :size]
    head = (xx - 32) ** 2 + (yy - 20) ** 2 <= 14 ** 2
    stalk = (np.abs(xx - 32) <= 3) & (yy >= 20) & (yy <= 62)
    foot = (np.abs(xx - 32) <= 12) & (yy >= 58)
    return head | stalk | foot


def test_solidity_is_high_for_a_dome_low_for_a_stalked_head_and_independent_of_scale():
    assert solidity(disc()) > 0.95
    assert solidity(head_on_stalk()) < 0.8
    assert abs(solidity(disc(128, 40)) - solidity(disc(64, 20))) < 0.02
    assert solidity(np.zeros((8, 8), bool)) is None


def test_track_solidity_is_a_median_that_outvotes_one_cut_view():
    crop = np.zeros((64, 64, 3), np.uint8)
    cut = disc() & (np.mgrid[:64, :64][1] < 40)  # a disc cut by the frame edge
    views = [TrackView(i, crop, m) for i, m in enumerate([disc(), disc(), cut])]
    assert track_solidity(views, min_pixels=50) > 0.95
    assert track_solidity(views, min_pixels=10 ** 6) is None


def test_shape_agreement_ramps_between_tolerance_and_limit():
    assert shape_agreement(0.9, 0.92, 0.04, 0.12) == 1.0
    assert shape_agreement(0.9, 0.7, 0.04, 0.12) == 0.0
    assert abs(shape_agreement(0.9, 0.82, 0.04, 0.12) - 0.5) < 1e-9
    assert shape_agreement(None, 0.8, 0.04, 0.12) is None


def test_node_veto_sends_a_high_score_between_far_apart_places_to_review():
    p = IdentityParams()
    assert propose(0.8, None, p, node=0.9)[0] == "auto-merge"
    # Without node evidence the score still counts (no negative evidence), but only a restarted track
    # auto-merges on it (tests/pipeline/identity/test_identity_place.py).
    assert propose(0.8, None, p, node=None, gap_registry=5)[0] == "auto-merge"
    proposal, reason = propose(0.8, None, p, node=0.2)
    assert proposal == "review" and "places them apart" in reason
    assert propose(0.2, None, p, node=0.2)[0] == "reject"


def test_same_colour_with_a_different_outline_gets_no_colour_credit():
    from app.engines.embedder.classical import ClassicalEmbedder
    from app.pipeline.identity import TrackInput, score_tracks

    rng = np.random.default_rng(0)
    crop = np.clip(rng.normal((200, 90, 90), 4, (64, 64, 3)), 0, 255).astype(np.uint8)  # one flat colour

    def track(tid, start, mask):
        # three whole-outline views: the cue abstains on fewer (shape_min_views)
        frames = np.arange(start, start + 5)
        return TrackInput(tid, frames, np.zeros(5, bool), [TrackView(start + i, crop, mask) for i in range(3)])

    pairs = {(p.a, p.b): p for p in score_tracks(
        [track(1, 0, disc()), track(2, 100, disc()), track(3, 200, head_on_stalk())],
        ClassicalEmbedder(), IdentityParams())}
    assert pairs[(1, 2)].components["shape"] == 1.0 and pairs[(1, 2)].components["hist"] > 0.5
    assert pairs[(1, 3)].components["shape"] == 0.0 and pairs[(1, 3)].components["hist"] == 0.0
    assert pairs[(1, 3)].components["hist_raw"] > 0.9  # the colours alone would have matched


def _frame(size=120, seed=0):
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal((200, 90, 90), 4, (size, size, 3)), 0, 255).astype(np.uint8)


def _paint(frame, mask, colour=(235, 160, 150)):
    out = frame.copy()
    out[mask] = colour
    return out


def _place(small, size=120, x0=28, y0=28):
    m = np.zeros((size, size), bool)
    h, w = small.shape
    m[y0:y0 + h, x0:x0 + w] = small
    return m


def test_outline_cut_flags_the_frame_edge_and_the_black_scope_border_not_a_dark_neighbour():
    from app.pipeline.identity.views import outline_cut

    frame = _frame()
    inside = _place(disc())
    assert not outline_cut(_paint(frame, inside), inside)
    at_edge = _place(disc()[:, 20:], x0=0)  # the left of the disc is out of frame
    assert outline_cut(_paint(frame, at_edge), at_edge)
    scoped = frame.copy()
    yy, xx = np.mgrid[:120, :120]
    scoped[xx + yy < 60] = 0  # the octagon's black corner
    corner = ((xx - 30) ** 2 + (yy - 30) ** 2 <= 20 ** 2) & (xx + yy >= 60)
    assert outline_cut(_paint(scoped, corner), corner)
    lumen = frame.copy()
    lumen[60, 50:53] = 0  # a few black lumen pixels beside a whole outline
    assert not outline_cut(_paint(lumen, inside), inside)
    assert not outline_cut(frame, np.zeros((120, 120), bool))


def test_shape_of_a_track_sliding_out_of_frame_comes_from_its_whole_outlines():
    """A stalked polyp seen whole in one track, and in another mostly while leaving the frame with its
    stalk cut off (a convex remainder): the cut views must not outvote the whole ones, or the two
    tracks of one polyp lose their colour credit (shape 0)."""
    from app.engines.embedder.classical import ClassicalEmbedder
    from app.pipeline.identity import TrackInput, make_view, score_tracks

    frame = _frame()
    stalked = _place(head_on_stalk())
    leaving = _place(head_on_stalk()[:34, 24:50], x0=0, y0=20)  # the head cut by the left edge, no stalk
    box = lambda m: (float(np.nonzero(m)[1].min()), float(np.nonzero(m)[0].min()),  # noqa: E731
                     float(np.nonzero(m)[1].max() + 1), float(np.nonzero(m)[0].max() + 1))

    def views(masks, start):
        return [make_view(_paint(frame, m), start + i, box(m), m) for i, m in enumerate(masks)]

    a_views = views([stalked] * 3, 0)
    b_views = views([leaving, leaving, leaving, stalked, stalked, stalked], 100)
    assert not any(v.cut for v in a_views)
    assert [v.cut for v in b_views] == [True, True, True, False, False, False]
    assert solidity(b_views[0].mask) - solidity(a_views[0].mask) > 0.12  # cut views alone: no agreement
    assert abs(track_solidity(b_views, 50) - track_solidity(a_views, 50)) < 1e-9

    def pair(b):
        return score_tracks([TrackInput(1, np.arange(0, 3), np.zeros(3, bool), a_views),
                             TrackInput(2, np.arange(100, 100 + len(b)), np.zeros(len(b), bool), b)],
                            ClassicalEmbedder(), IdentityParams())[0]

    assert pair(b_views).components["shape"] == 1.0 and pair(b_views).components["hist"] > 0.5
    # Fewer than shape_min_views whole outlines (here two, the rest cut): the cue abstains (no factor),
    # it does not judge the lesion by its cut views.
    few = pair(b_views[:5])
    assert few.components["shape"] is None and few.components["hist"] > 0.5
    # With every view cut the track keeps a value (the cut outlines are all there is).
    assert track_solidity(b_views[:3], 50) == solidity(b_views[0].mask)


def bitten(degrees, size=64, r=20):
    """A disc with a wedge missing: the ragged mask of a tracker regrowing after an occlusion."""
    yy, xx = np.mgrid[:size, :size]
    angle = np.degrees(np.arctan2(yy - size / 2, xx - size / 2)) % 360
    return disc(size, r) & ~(angle < degrees)


def test_a_solidity_difference_within_the_tracks_own_mask_scatter_is_no_shape_evidence():
    """One sessile polyp's track whose masks regrew ragged (app.synth seed 79 at realistic
    speed: whole-outline views 0.61-0.98) lost its colour credit against the polyp's clean tracks. The
    difference is judged against the scatter of each track's own views; a track whose views agree on a
    concave outline still gets none."""
    from app.engines.embedder.classical import ClassicalEmbedder
    from app.pipeline.identity import TrackInput, score_tracks
    from app.pipeline.identity.shape import whole_outline_spread

    rng = np.random.default_rng(0)
    crop = np.clip(rng.normal((200, 90, 90), 4, (64, 64, 3)), 0, 255).astype(np.uint8)

    def track(tid, start, masks):
        frames = np.arange(start, start + len(masks))
        return TrackInput(tid, frames, np.zeros(len(masks), bool),
                          [TrackView(start + i, crop, m) for i, m in enumerate(masks)])

    ragged = [disc(), disc(), bitten(90), bitten(120)]
    spread = whole_outline_spread(np.array([solidity(m) for m in ragged]), None)
    assert spread > 0.08
    assert whole_outline_spread(np.array([solidity(disc())] * 3), None) == 0.0
    pairs = {(p.a, p.b): p for p in score_tracks(
        [track(1, 0, [disc()] * 3), track(2, 100, ragged), track(3, 200, [head_on_stalk()] * 3)],
        ClassicalEmbedder(), IdentityParams())}
    assert pairs[(1, 2)].components["shape"] == 1.0 and pairs[(1, 2)].components["hist"] > 0.5
    assert pairs[(1, 3)].components["shape"] == 0.0
    strict = {(p.a, p.b): p for p in score_tracks(
        [track(1, 0, [disc()] * 3), track(2, 100, ragged)], ClassicalEmbedder(),
        IdentityParams(shape_noise_scale=0.0))}
    assert strict[(1, 2)].components["shape"] < 0.5  # the plain ramp
    assert shape_agreement(0.9, 0.7, 0.04, 0.12, noise=0.17) == 1.0
    assert abs(shape_agreement(0.9, 0.7, 0.04, 0.12, noise=0.12) - 0.5) < 1e-9


def test_a_track_without_three_whole_outlines_has_no_shape_evidence():
    """Seen on app.synth seed 73 at realistic speed: a stalked polyp's withdrawal track had every
    view cut by the frame edge (solidity 0.94-0.99, a convex remainder), its insertion track showed the
    stalk (0.85): the cut-view fallback zeroed the pair's colour credit. A median of fewer than
    shape_min_views whole outlines is no shape evidence: the cue abstains instead."""
    from app.engines.embedder.classical import ClassicalEmbedder
    from app.pipeline.identity import TrackInput, make_view, score_tracks

    frame = _frame()
    stalked = _place(head_on_stalk())
    leaving = _place(head_on_stalk()[:34, 24:50], x0=0, y0=20)
    box = lambda m: (float(np.nonzero(m)[1].min()), float(np.nonzero(m)[0].min()),  # noqa: E731
                     float(np.nonzero(m)[1].max() + 1), float(np.nonzero(m)[0].max() + 1))
    whole = [make_view(_paint(frame, stalked), i, box(stalked), stalked) for i in range(4)]
    cut = [make_view(_paint(frame, leaving), 100 + i, box(leaving), leaving) for i in range(4)]
    assert all(v.cut for v in cut) and not any(v.cut for v in whole)
    (pair,) = score_tracks([TrackInput(1, np.arange(0, 4), np.zeros(4, bool), whole),
                            TrackInput(2, np.arange(100, 104), np.zeros(4, bool), cut)],
                           ClassicalEmbedder(), IdentityParams())
    assert pair.components["shape"] is None
    assert pair.components["hist"] > 0.5  # the colour counts in full
    assert IdentityParams().shape_min_views == 3
