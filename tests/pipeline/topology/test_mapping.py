"""The forward-only state machine on hand-made descriptors (no video)."""

from __future__ import annotations

import numpy as np

from app.pipeline.topology.mapping import MappingParams, build_map, mapping_revisits
from app.pipeline.topology.revisits import assignment_gaps, summarize


def drifting(n: int, dim: int = 64, step: float = 0.08, seed: int = 0) -> np.ndarray:
    """Unit descriptors of a camera moving steadily: neighbours similar, far frames unrelated."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(0, step, (n, dim)), axis=0) + rng.normal(0, 0.01, (n, dim))
    x -= x.mean(axis=0)
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def forward_then_back(n: int) -> np.ndarray:
    half = drifting(n // 2)
    rng = np.random.default_rng(1)
    back = half[::-1] + rng.normal(0, 0.01, half.shape).astype(np.float32)
    back /= np.linalg.norm(back, axis=1, keepdims=True)
    return np.vstack([half, back])


def test_nodes_hold_3_to_10_views_and_short_ones_are_rejects():
    d = drifting(600)
    m = build_map(d, lambda i, ref: i - ref < 40, MappingParams(tau_s=0.97))
    assert len(m.nodes) > 5
    assert all(3 <= len(n.views) <= 10 for n in m.nodes)
    assert all(len(r.views) < 3 for r in m.rejects)
    assert [n.id for n in m.nodes] == list(range(len(m.nodes)))
    views = [v for n in m.nodes for v in n.views]
    assert views == sorted(views) and len(set(views)) == len(views)


def test_views_are_spaced_more_than_the_update_gap_unless_forced():
    d = drifting(400)
    p = MappingParams(tau_s=0.97)
    m = build_map(d, lambda i, ref: True, p)
    for n in m.nodes:
        gaps = np.diff(n.views)
        assert (gaps > p.min_update_gap).all()


def test_failed_verification_closes_the_node_and_drops_that_frame():
    d = np.tile(drifting(10)[3], (50, 1))        # a frozen camera: everything redundant
    m = build_map(d, lambda i, ref: i < 20, MappingParams(tau_s=0.5, max_skipped=7))
    # views at 0, 7, 14; the forced check at 21 fails, so frame 21 belongs to no node
    assert m.nodes[0].views == [0, 7, 14]
    assert m.nodes[0].closed_by == "verify_failed"
    assert m.members[20] == 0 and m.members[21] == -1
    assert m.rejects[0].views[0] == 22       # the next frame opens the next proto-node


def test_mapping_alone_never_yields_a_revisit_even_when_the_camera_comes_back():
    d = forward_then_back(800)
    m = build_map(d, lambda i, ref: i - ref < 60, MappingParams(tau_s=0.97))
    assert mapping_revisits(m) == 0
    assert (np.diff(m.growth) >= 0).all()
    frames = np.arange(d.shape[0])
    first = np.array([n.first for n in m.nodes])
    last = np.array([n.last for n in m.nodes])
    gaps = assignment_gaps(frames, m.members, first, last)
    events, summary = summarize(m.members, gaps, 150)
    assert summary.events == 0 and summary.max_gap <= MappingParams().max_skipped + 1
    # the withdrawal half has the same descriptors, yet it only ever opened new nodes
    assert m.members[-1] == -1 or m.members[-1] == len(m.nodes) - 1
