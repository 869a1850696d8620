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
