from __future__ import annotations

import numpy as np

from app.pipeline.topology.localize import LocalizationParams, localize, node_similarity, transition_matrix
from app.pipeline.topology.mapping import MappingParams, build_map
from app.pipeline.topology.variants import default_cut, entry_node_ids, relocalize
from tests.pipeline.topology.test_mapping import forward_then_back


def test_transition_rows_are_distributions_and_symmetric():
    t = transition_matrix(20, 0.95, 2)
    assert np.allclose(t.sum(axis=1), 1.0)
    assert np.allclose(t[2:-2, 2:-2], t[2:-2, 2:-2].T)   # no forward bias away from the chain ends
    assert np.isclose(t[10, 8:13].sum(), 0.95)
    small = transition_matrix(3, 0.95, 2)
    assert np.allclose(small, 1 / 3)


def test_node_similarity_is_max_over_views():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 8)).astype(np.float32)
    views = rng.normal(size=(7, 8)).astype(np.float32)
    owner = np.array([2, 0, 0, 1, 2, 1, 0])
    s = node_similarity(q, views, owner, 3)
    full = q @ views.T
    for n in range(3):
        assert np.allclose(s[:, n], full[:, owner == n].max(axis=1))


def test_withdrawal_frames_localize_at_their_insertion_nodes():
    d = forward_then_back(800)
    m = build_map(d, lambda i, ref: i - ref < 60, MappingParams(tau_s=0.97))
    cut = default_cut(d.shape[0])
    ids = entry_node_ids(m, cut)
    out = relocalize(d, m, cut, LocalizationParams(sim_lo=0.0, sim_hi=1.0))
    loc = out["entry_tp050"].localization
    assert set(out) == {"entry_tp050", "entry_tp033", "full_tp050"}
    assert out["entry_tp050"].node_ids == ids
    # a withdrawal frame r sees the place of insertion frame 799 - r; places no node covers
    # (rejected stretches) are rightly left unlocalized, so they are not asked for
    covered = np.zeros(800, bool)
    for n in m.nodes:
        covered[max(0, n.first - 5):n.last + 6] = True
    late = (loc.query > cut + 20) & covered[799 - loc.query]
    ok = 0
    for q, n in zip(loc.query[late], loc.node[late], strict=True):
        if n < 0:
            continue
        node = m.nodes[n]
        ok += node.first - 30 <= 799 - q <= node.last + 30
    localized = int((loc.node[late] >= 0).sum())
    assert localized >= 0.7 * late.sum()
    assert ok >= 0.9 * localized
    assert out["entry_tp050"].summary.events > 0


def test_below_the_gate_means_not_localized():
    d = forward_then_back(400)
    m = build_map(d, lambda i, ref: i - ref < 60, MappingParams(tau_s=0.97))
    views, owner = m.view_matrix(d)
    loc = localize(d, views, owner, len(m.nodes), LocalizationParams(), gate=1.01)
    assert (loc.node == -1).all()
    assert (loc.best >= 0).all()


def test_sequence_similarity_follows_a_backward_pass():
    from app.pipeline.topology.localize import sequence_similarity

    rng = np.random.default_rng(0)
    base = rng.normal(size=(60, 16))
    # frames 60..119 revisit 59..0 backwards, each with independent noise
    noisy = base[::-1] + rng.normal(scale=1.2, size=base.shape)
    d = np.vstack([base, noisy])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    query, views = np.arange(70, 110), np.arange(0, 60)
    single = d[query] @ d[views].T
    seq = sequence_similarity(d, query, views, 4, (-1.0, 0.0, 1.0))
    truth = 119 - query
    assert (views[seq.argmax(1)] == truth).mean() > (views[single.argmax(1)] == truth).mean()
    assert (views[seq.argmax(1)] == truth).mean() >= 0.9


def test_one_shared_pass_scores_each_view_set_as_a_pass_of_its_own():
    """The variants' maps and rejects are scored in one pass over the queries; every set must get what
    a pass over it alone gives, also at the ends of the procedure and for strided queries."""
    from app.pipeline.topology.localize import sequence_similarities, sequence_similarity

    rng = np.random.default_rng(3)
    d = rng.normal(size=(230, 12)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sets = [np.array([0, 1, 40, 41, 42, 90]), np.array([3, 120, 229]), np.array([], np.int64), np.arange(150, 200, 7)]
    slopes = (-1.0, -0.5, 0.0, 0.5, 1.0)
    for query in (np.arange(230), np.arange(0, 230, 3)):
        together = sequence_similarities(d, query, sets, 4, slopes, block=64)
        for rows, got in zip(sets, together, strict=True):
            assert got.shape == (query.size, rows.size)
            if rows.size:
                np.testing.assert_allclose(got, sequence_similarity(d, query, rows, 4, slopes, block=50), atol=1e-5)
    # by hand for one query and view: the best slope's mean over the offsets, clipped at the ends
    q, v = 2, 41
    by_slope = [np.mean([d[np.clip(q + k, 0, 229)] @ d[np.clip(v + int(round(s * k)), 0, 229)]
                         for k in range(-4, 5)]) for s in slopes]
    got = sequence_similarities(d, np.arange(230), sets[:1], 4, slopes)[0]
    assert np.isclose(got[q, 3], max(by_slope), atol=1e-5)


def _colon_with_a_reject(seed: int, withdrawal: list[int]):
    """Descriptors of an insertion through places 0..9 (10 frames each) and then `withdrawal` (a place
    per frame); each place looks like its neighbours only. Nodes hold three insertion frames of every
    place but 4, whose frames 42 and 46 are rejects."""
    rng = np.random.default_rng(seed)
    walk = rng.normal(size=(11, 64))
    centres = walk[:-1] + walk[1:]
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    places = np.array(list(np.repeat(np.arange(10), 10)) + withdrawal)
    d = centres[places] + rng.normal(scale=0.05, size=(places.size, 64))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    node_places = [0, 1, 2, 3, 5, 6, 7, 8, 9]
    rows = np.array([10 * p + k for p in node_places for k in (2, 5, 8)])
    owner = np.repeat(np.arange(len(node_places)), 3)
    return d, rows, owner, np.array([42, 46])


def test_a_frame_like_a_reject_beside_the_filter_is_localized_one_far_away_is_not():
    """Insertion passes places 0..9; place 4 became a reject (chain position 4, between the nodes of
    places 3 and 5). The withdrawal jumps to place 4 while at place 8 (far: diffusion, N), then passes
    it again coming from place 5 (beside the filter: localized at a neighbour node)."""
    withdrawal = [9] * 10 + [8] * 10 + [4] * 5 + [8] * 5 + [7] * 10 + [6] * 10 + [5] * 10 + [4] * 10 + [3] * 10
    d, rows, owner, reject_rows = _colon_with_a_reject(0, withdrawal)
    far = np.arange(120, 125)                     # the jump to place 4 from place 8
    near = np.arange(160, 170)                    # place 4 again, right after place 5
    base = LocalizationParams(seq_half=0, sim_lo=0.0, sim_hi=1.0)

    def run(hops: int):
        from dataclasses import replace
        return localize(d, d[rows], owner, int(owner.max()) + 1, replace(base, reject_hops=hops), 0.5,
                        d[reject_rows], view_rows=rows, reject_rows=reject_rows)

    kept = run(0)
    # the jump's first frames diffuse; a diffused frame pulls the filter toward the reject's neighbours
    # (l_reject), so a jump that lasts may end localized, but only beside the reject
    assert (kept.node[far[:3]] == -1).all()
    assert set(kept.node[far][kept.node[far] >= 0]) <= {3, 4}
    assert (kept.node[near] >= 0).mean() >= 0.8
    assert set(kept.node[near][kept.node[near] >= 0]) <= {3, 4}    # the nodes of places 3 and 5
    always = run(-1)                              # ColonMapper's rule: every such frame diffuses
    assert (always.node[near] == -1).all() and (always.node[far] == -1).all()


def _slow_colon(rng: np.random.Generator, frames_per_place: int, places: int = 30, dim: int = 64):
    """Descriptors of a camera drifting through `places` places, frames_per_place frames each, with
    appearance blending smoothly from one place to the next (as a slow camera sees the wall)."""
    walk = rng.normal(size=(places + 1, dim))
    t = np.arange(places * frames_per_place) / frames_per_place
    k = np.minimum(t.astype(int), places - 1)
    w = (t - k)[:, None]
    d = (1 - w) * walk[k] + w * walk[k + 1] + rng.normal(scale=0.15, size=(t.size, dim))
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def test_sequence_taps_step_registry_frames_apart():
    """With step s the taps are s frames apart: the same score as step 1 on every s-th frame."""
    from app.pipeline.topology.localize import sequence_similarities

    d = _slow_colon(np.random.default_rng(4), 8, places=20)
    rows = np.arange(0, d.shape[0], 7)
    slopes = (-1.0, 0.0, 1.0)
    got = sequence_similarities(d, np.arange(0, d.shape[0], 3), [rows], 4, slopes, block=40, step=3)[0]
    sub = d[::3]                                     # queries and views all on multiples of 3 ...
    ref = sequence_similarities(sub, np.arange(sub.shape[0]), [rows // 3], 4, slopes)[0]
    on_grid = rows % 3 == 0
    inner = slice(8, -8)                              # ... away from the ends, where clipping differs
    np.testing.assert_allclose(got[inner][:, on_grid], ref[inner][:, on_grid], atol=1e-5)


def test_a_look_alike_burst_shorter_than_the_temporal_scale_does_not_move_a_slow_withdrawal():
    """At realistic speed 11 consecutive frames see ~2 mm of colon: a burst of 12 frames that look like
    another place (a close-up of plain wall, water) filled the whole sequence window, and the filter
    followed it to the look-alike place. The calibrated temporal scale spaces the taps so the same
    11 taps span several places, and the burst is a minority of them."""
    from dataclasses import replace

    from app.pipeline.topology.calibrate import CalibrationParams, temporal_scale

    rng = np.random.default_rng(1)
    per_place = 24                                   # a slow camera: many frames per place
    ins = _slow_colon(rng, per_place)
    places = ins.shape[0] // per_place
    wd = ins[::-1].copy() + rng.normal(scale=0.05, size=ins.shape).astype(np.float32)
    wd /= np.linalg.norm(wd, axis=1, keepdims=True)
    d = np.vstack([ins, wd]).astype(np.float32)
    n = ins.shape[0]
    # withdrawal frames at place 12 look like place 25 for 12 frames
    burst = np.arange(n + (places - 12) * per_place - 6, n + (places - 12) * per_place + 6)
    d[burst] = ins[25 * per_place + per_place // 2] + rng.normal(scale=0.05, size=(burst.size, ins.shape[1]))
    d[burst] /= np.linalg.norm(d[burst], axis=1, keepdims=True)
    # a node per place, views every 6 frames, from the insertion only
    rows = np.array([p * per_place + k for p in range(places) for k in range(0, per_place, 6)])
    owner = rows // per_place
    sim_lo = float(np.median(np.einsum("ij,ij->i", ins[: n // 2], ins[n // 2:])))
    step, _ = temporal_scale(d, sim_lo, CalibrationParams(), np.random.default_rng(0))
    assert 3 <= step <= 16
    base = LocalizationParams(sim_lo=sim_lo, sim_hi=float(np.median(np.einsum("ij,ij->i", d[:-1], d[1:]))))

    def place_of(params: LocalizationParams) -> np.ndarray:
        loc = localize(d, d[rows], owner, places, params, 0.5, view_rows=rows)
        return loc.best[burst]

    assert (np.abs(place_of(replace(base, seq_step=step)) - 12) <= 1).all()
    assert (np.abs(place_of(base) - 25) <= 1).any()          # one-frame taps: the burst wins


def test_a_dwell_on_a_reject_place_pulls_the_filter_to_its_neighbours():
    """The withdrawal runs past place 5 fast and dwells on place 4, a reject. The filter is still at
    place 6's node, two chain positions off, so every frame of the dwell diffused; a diffused frame did
    not move the filter and the whole dwell stayed N (145 frames of one pause on app.synth seed 7).
    Now each diffused frame is weak evidence for the reject's two neighbours, and the dwell is
    localized there after a few frames."""
    withdrawal = [9] * 10 + [8] * 10 + [7] * 10 + [6] * 10 + [4] * 40 + [3] * 10
    d, rows, owner, reject_rows = _colon_with_a_reject(2, withdrawal)
    dwell = np.arange(140, 180)
    from dataclasses import replace
    base = LocalizationParams(seq_half=0, sim_lo=0.0, sim_hi=1.0)

    def run(params: LocalizationParams):
        return localize(d, d[rows], owner, int(owner.max()) + 1, params, 0.5, d[reject_rows], view_rows=rows,
                        reject_rows=reject_rows)

    loc = run(base)
    assert loc.node[dwell[0]] == -1                           # the first frame diffuses, as before
    later = loc.node[dwell[10:]]
    assert (later >= 0).mean() >= 0.9
    assert set(later[later >= 0]) <= {3, 4}                    # the nodes of places 3 and 5
    stuck = run(replace(base, l_reject=0.0))                  # a diffused frame left the filter alone
    assert (stuck.node[dwell] == -1).all()


def test_rejects_past_the_end_of_the_chain_are_a_stretch_the_map_lacks():
    """Places 8-12 (the deep end, a plain cecum) left only rejects. A reject is 'beside' the filter's
    node when it lies between that node and the next; past the last node nothing bounds it. Once a
    diffused frame pulled the filter toward its reject's neighbours (l_reject), it reached the last
    node and the withdrawal's frames at places 10-12 (30-50 mm deeper than any node on app.synth seed
    205) were localized there. Rejects within one sequence window of the end still count as beside."""
    rng = np.random.default_rng(3)
    walk = rng.normal(size=(14, 64))
    centres = walk[:-1] + walk[1:]
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    places = np.array(list(np.repeat(np.arange(13), 10)) + list(np.repeat(np.arange(12, -1, -1), 10)))
    d = centres[places] + rng.normal(scale=0.05, size=(places.size, 64))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    rows = np.array([10 * p + k for p in range(8) for k in (2, 5, 8)])
    owner = np.repeat(np.arange(8), 3)
    reject_rows = np.array([10 * p + k for p in range(8, 13) for k in (2, 6)])
    params = LocalizationParams(seq_half=0, sim_lo=0.0, sim_hi=1.0)
    loc = localize(d, d[rows], owner, 8, params, 0.5, d[reject_rows], view_rows=rows, reject_rows=reject_rows)
    deep = np.flatnonzero((places >= 10) & (np.arange(places.size) >= 130))
    assert (loc.node[deep] == -1).all()
    back = np.flatnonzero((places <= 6) & (np.arange(places.size) >= 130))
    assert (loc.node[back] >= 0).mean() >= 0.9
    assert (np.abs(loc.node[back][loc.node[back] >= 0] - places[back][loc.node[back] >= 0]) <= 1).all()


def _reference_inputs(d, query, spec, params):
    """likelihood_inputs' rule on whole (Q, V) matrices, as it was computed before it went block by block."""
    from app.pipeline.topology.localize import sequence_similarities

    per_view, rsim = sequence_similarities(d, query, [spec.view_rows, spec.reject_rows], params.seq_half,
                                           tuple(params.seq_slopes), step=params.seq_step)
    n, owner = spec.n_nodes, spec.owner
    sims = np.full((query.size, n), -1.0, np.float32)
    starts = np.searchsorted(owner, np.arange(n))
    sims[:] = np.maximum.reduceat(per_view, starts, axis=1)
    rs = np.sort(rsim, axis=1)[:, -min(3, rsim.shape[1]):].mean(axis=1)
    m3 = np.sort(sims, axis=1)[:, -min(3, n):].mean(axis=1)
    diffuse = rs > m3
    firsts = np.full(n, np.iinfo(np.int64).max, np.int64)
    np.minimum.at(firsts, owner, spec.view_rows)
    gap = np.searchsorted(np.sort(firsts), spec.reject_rows)
    reach = 2 * max(params.seq_half, 1) * max(params.seq_step, 1)
    past = ((gap >= n) & (spec.reject_rows - spec.view_rows[owner == n - 1].max() > reach)) | (
        (gap <= 0) & (spec.view_rows[owner == 0].min() - spec.reject_rows > reach))
    gap[past] = np.iinfo(np.int32).max
    reject_at = np.full(query.size, -1, np.int64)
    reject_at[diffuse] = gap[np.argmax(rsim[diffuse], axis=1)]
    return sims, reject_at


def test_inputs_reduced_block_by_block_are_those_of_the_whole_matrices(monkeypatch):
    """Each block of queries is reduced to nodes and rejects as it comes (no (Q, V) matrix is kept), and
    views are gathered a few columns at a time: the same bits as reducing whole matrices, across block
    boundaries (2,600 queries: three blocks), and the filter reading its likelihoods in blocks gives the
    same localization as reading them at once."""
    from app.pipeline.topology import localize as loc
    from app.pipeline.topology.localize import (
        MapSpec,
        likelihood_inputs,
        sequence_blocks,
        sequence_similarities,
    )

    d = _slow_colon(np.random.default_rng(8), 20, places=130, dim=24)
    size = d.shape[0]
    view_rows = np.arange(3, size, 9)
    view_rows = view_rows[(view_rows < 1000) | (view_rows >= 1300)]     # a stretch the map lacks ...
    owner = np.repeat(np.arange(view_rows.size // 3 + 1), 3)[:view_rows.size]
    reject_rows = np.r_[np.arange(1010, 1300, 40), np.arange(5, size, 397)]   # ... where rejects are
    reject_rows.sort()
    params = LocalizationParams(seq_step=2)
    spec = MapSpec(d[view_rows], owner, int(owner.max()) + 1, view_rows, d[reject_rows], reject_rows)
    query = np.arange(size)
    sims, reject_at = likelihood_inputs(d, query, [spec], params)[0]
    ref_sims, ref_at = _reference_inputs(d, query, spec, params)
    assert np.array_equal(sims, ref_sims) and np.array_equal(reject_at, ref_at)
    assert (reject_at >= 0).any()

    whole = sequence_similarities(d, query, [view_rows], 5, (-1.0, 0.0, 1.0), step=2)[0]
    narrow = np.vstack([parts[0] for _, parts in sequence_blocks(d, query, [view_rows], 5, (-1.0, 0.0, 1.0),
                                                                 step=2, columns=7)])
    assert np.array_equal(whole, narrow)

    run = lambda: localize(d, spec.views, owner, spec.n_nodes, params, 0.5, spec.reject_views,  # noqa: E731
                           view_rows=view_rows, reject_rows=reject_rows, inputs=(sims, reject_at))
    blocked = run()
    monkeypatch.setattr(loc, "LIKE_BLOCK", 10 ** 9)
    at_once = run()
    monkeypatch.setattr(loc, "LIKE_BLOCK", 5)
    tiny = run()
    for other in (at_once, tiny):
        assert all(np.array_equal(getattr(blocked, f), getattr(other, f)) for f in ("node", "mass", "best"))
