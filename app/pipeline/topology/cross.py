"""Localizing one procedure's frames against another procedure's map (ColonMapper's protocol across
examinations): B's registry frames run through Layer 1's Bayesian filter and gate (`localize`) against
A's entry map, and the result is read out per B node as a correspondence to an A node.

Only stored descriptors are used (decoding a video again would cost more than the link may), in the
columns both procedures' descriptors share (app/engines/descriptor/shared.py), renormalised. The
two are stacked into one array, A's rows first, then a block of zero rows wide enough that no
sequence tap of a B frame reaches an A frame, then B's rows; the filter's views are A's and its
queries B's (`localize(..., query=...)`).

Nothing assumes the two withdrawals took the same time: the filter moves by place, not by clock, its
sequence matcher spaces its taps by B's own temporal scale (B's calibrated `seq_step`) and takes the
best of several slopes, i.e. ratios of A's speed to B's. The similarity scale is measured anew on
the two procedures together (`cross_calibration`), without ground truth: the shared columns of two
examinations never score like consecutive frames of one."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from app.pipeline.topology.localize import LocalizationParams, localize
from app.pipeline.topology.mapping import NodeMap
from app.pipeline.topology.variants import entry_node_ids


@dataclass(frozen=True)
class CrossParams:
    gate: float = 0.5                 # the adopted variant's gate (entry_tp050)
    # sim_lo: this percentile of the similarity of random A/B frame pairs (mostly other places)
    lo_percentile: float = 50.0
    # sim_hi: this percentile, over B's frames, of each frame's best similarity to A's views: what a
    # frame of B scores at its place in A
    hi_percentile: float = 50.0
    pairs: int = 20000                # random pairs for sim_lo
    # slopes of the sequence matcher: A's frames per B frame along a pass (negative: opposite
    # directions); 0.5-2 covers one examination twice as fast as the other
    seq_slopes: tuple[float, ...] = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0)
    # a B node corresponds to an A node when at least this share of its frames is localized
    min_localized_share: float = 0.3
    # frames within this many A nodes of the node's match agree with it
    agree_hops: int = 1
    seed: int = 0


@dataclass(frozen=True)
class NodeMatch:
    b_node: int
    a_node: int | None               # None: too few of its frames localized
    confidence: float                # share of its frames localized within agree_hops of a_node
    localized_share: float
    frames: int

    def to_dict(self) -> dict[str, Any]:
        return {"b_node": self.b_node, "a_node": self.a_node, "confidence": round(self.confidence, 4),
                "localized_share": round(self.localized_share, 4), "frames": self.frames}


@dataclass
class CrossLocalization:
    frame_node: np.ndarray            # (R_b,) A node id per B registry frame, -1 where not localized
    mass: np.ndarray                  # (R_b,) posterior mass of the best 7-node window
    matches: list[NodeMatch]          # one per B node, in B's node order
    params: LocalizationParams        # as run (calibrated in the shared space)
    calibration: dict[str, float]
    map_nodes: list[int]              # A's nodes localized against (its entry map)

    def to_dict(self) -> dict[str, Any]:
        loc = asdict(self.params)
        loc["seq_slopes"] = list(self.params.seq_slopes)
        return {"frame_node": [int(n) if n >= 0 else None for n in self.frame_node],
                "mass": np.round(self.mass.astype(np.float64), 4).tolist(),
                "matches": [m.to_dict() for m in self.matches],
                "localized_fraction": round(float(np.mean(self.frame_node >= 0)) if self.frame_node.size else 0.0, 4),
                "localization": loc, "calibration": self.calibration, "map_nodes": list(self.map_nodes)}


def shared_space(descriptors: np.ndarray, columns: slice) -> np.ndarray:
    d = np.ascontiguousarray(descriptors[:, columns], np.float32)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)


def cross_calibration(a: np.ndarray, b: np.ndarray, view_rows: np.ndarray, params: CrossParams
                      ) -> dict[str, float]:
    rng = np.random.default_rng(params.seed)
    n = min(params.pairs, a.shape[0] * b.shape[0])
    ia, ib = rng.integers(0, a.shape[0], n), rng.integers(0, b.shape[0], n)
    chance = np.einsum("ij,ij->i", a[ia], b[ib])
    best = np.empty(b.shape[0], np.float32)
    views = a[view_rows]
    for s in range(0, b.shape[0], 2048):
        best[s:s + 2048] = (b[s:s + 2048] @ views.T).max(axis=1)
    lo = float(np.percentile(chance, params.lo_percentile))
    hi = float(np.percentile(best, params.hi_percentile))
    return {"sim_lo": lo, "sim_hi": max(hi, lo + 1e-3), "chance_median": float(np.median(chance)),
            "best_median": float(np.median(best))}


def localize_across(desc_a: np.ndarray, map_a: NodeMap, desc_b: np.ndarray, map_b: NodeMap,
                    base: LocalizationParams, columns: slice, seq_step_b: int, cut_a: int,
                    params: CrossParams | None = None) -> CrossLocalization:
    """B's registry frames against A's entry map (the nodes and rejects A's mapping started before its
    cut `cut_a`). The entry map covers the colon to the cecum, and its node ids are the ones A's own
    localization gives A's frames (Layer 4 places A's lesions by them), so a B frame and an A frame at
    one place get one id; A's withdrawal nodes repeat places under other ids. `base`: A's
    localization parameters (the filter's constants); `seq_step_b`: B's calibrated temporal scale;
    `columns`: the shared descriptor columns."""
    params = params or CrossParams()
    a, b = shared_space(desc_a, columns), shared_space(desc_b, columns)
    ids = entry_node_ids(map_a, cut_a)
    if not ids or b.shape[0] == 0:
        empty = np.full(b.shape[0], -1, np.int64)
        return CrossLocalization(empty, np.zeros(b.shape[0], np.float32), _matches(empty, map_b, params),
                                 base, {}, ids)
    views, owner = map_a.view_matrix(a, ids)
    rows = np.asarray([v for nid in ids for v in map_a.nodes[nid].views], np.int64)
    cal = cross_calibration(a, b, rows, params)
    loc_params = replace(base, sim_lo=cal["sim_lo"], sim_hi=cal["sim_hi"], seq_step=max(1, int(seq_step_b)),
                         seq_slopes=tuple(params.seq_slopes), query_step=1)
    max_slope = max(abs(s) for s in loc_params.seq_slopes)
    pad = int(np.ceil(max(loc_params.seq_half, 1) * loc_params.seq_step * max(max_slope, 1.0))) + 1
    stacked = np.vstack([a, np.zeros((pad, a.shape[1]), np.float32), b])
    offset = a.shape[0] + pad
    reject_rows = np.asarray([v for r in map_a.rejects if r.first < cut_a for v in r.views], np.int64)
    loc = localize(stacked, views, owner, len(ids), loc_params, params.gate,
                   stacked[reject_rows] if reject_rows.size else None, np.asarray(ids), rows,
                   reject_rows if reject_rows.size else None, query=offset + np.arange(b.shape[0]))
    return CrossLocalization(loc.node, loc.mass, _matches(loc.node, map_b, params), loc_params, cal, ids)


def _matches(frame_node: np.ndarray, map_b: NodeMap, params: CrossParams) -> list[NodeMatch]:
    """Per B node: the A node its frames are localized at (the median: a pass through the node may
    start and end a node apart), and how many of them agree with it."""
    out = []
    for node in map_b.nodes:
        span = frame_node[node.first:node.last + 1]
        placed = span[span >= 0]
        share = placed.size / max(span.size, 1)
        if placed.size == 0 or share < params.min_localized_share:
            out.append(NodeMatch(node.id, None, 0.0, share, int(span.size)))
            continue
        match = int(np.median(placed))
        agree = np.abs(placed - match) <= params.agree_hops
        out.append(NodeMatch(node.id, match, float(agree.sum()) / max(span.size, 1), share, int(span.size)))
    return out
