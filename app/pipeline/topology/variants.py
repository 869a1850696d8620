"""Entry-map cut and the localization variants reported side by side.

entry_tp050 (adopted): nodes created before the cut, gate 0.5; entry_tp033: same map, gate 0.33;
full_tp050: every node, gate 0.5. Every registry frame is queried (insertion frames too: their
re-localization jumps are part of the paper's assignment figure)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from app.pipeline.topology.localize import (
    Localization,
    LocalizationParams,
    MapSpec,
    likelihood_inputs,
    localize,
    query_rows,
)
from app.pipeline.topology.mapping import NodeMap
from app.pipeline.topology.revisits import RevisitSummary, assignment_gaps, event_runs, summarize

ADOPTED = "entry_tp050"
VARIANTS: dict[str, tuple[str, float]] = {
    "entry_tp050": ("entry", 0.5),
    "entry_tp033": ("entry", 0.33),
    "full_tp050": ("full", 0.5),
}


def default_cut(registry_size: int) -> int:
    """Median registry index: the paper's default end of insertion."""
    return registry_size // 2


def entry_node_ids(node_map: NodeMap, cut: int) -> list[int]:
    """Nodes the mapping had started before the cut (the map as it stood at the end of insertion)."""
    return [n.id for n in node_map.nodes if n.first < cut]


@dataclass
class VariantResult:
    name: str
    map_kind: str
    gate: float
    node_ids: list[int]
    localization: Localization
    gaps: np.ndarray
    events: np.ndarray
    summary: RevisitSummary

    def to_json(self, stride: int, revisit_gap: int) -> dict[str, Any]:
        loc = self.localization
        node = [int(n) if n >= 0 else None for n in loc.node]
        runs = event_runs(loc.query, self.events, loc.node)
        for run in runs:
            run["first_frame"] = run["first_registry"] * stride
            run["last_frame"] = run["last_registry"] * stride
        ev = np.flatnonzero(self.events)
        return {
            "map": self.map_kind, "gate": self.gate, "map_nodes": len(self.node_ids),
            "summary": self.summary.to_json(),
            "assignments": {
                "video_frame": (loc.query * stride).tolist(),
                "registry_index": loc.query.tolist(),
                "node": node,
                "mass": np.round(loc.mass.astype(np.float64), 4).tolist(),
            },
            "revisit_events": {
                "gap_threshold": revisit_gap,
                "video_frame": (loc.query[ev] * stride).tolist(),
                "registry_index": loc.query[ev].tolist(),
                "node": loc.node[ev].tolist(),
                "gap": self.gaps[ev].tolist(),
                "runs": runs,
            },
        }


def relocalize(descriptors: np.ndarray, node_map: NodeMap, cut: int, params: LocalizationParams,
               revisit_gap: int = 150, variants: dict[str, tuple[str, float]] | None = None
               ) -> dict[str, VariantResult]:
    """All variants from stored descriptors and map: what runs again when the physician moves the cut."""
    first = np.array([n.first for n in node_map.nodes], np.int64)
    last = np.array([n.last for n in node_map.nodes], np.int64)
    plans = []
    for name, (kind, gate) in (variants or VARIANTS).items():
        ids = entry_node_ids(node_map, cut) if kind == "entry" else [n.id for n in node_map.nodes]
        rejects = [r for r in node_map.rejects if kind == "full" or r.first < cut]
        reject_rows = np.asarray([v for r in rejects for v in r.views], np.int64)
        reject_views = descriptors[reject_rows] if reject_rows.size else None
        if ids:
            views, owner = node_map.view_matrix(descriptors, ids)
            rows = np.asarray([v for nid in ids for v in node_map.nodes[nid].views], np.int64)
        else:
            views, owner, rows = descriptors[:0], np.zeros(0, np.int64), np.zeros(0, np.int64)
        plans.append((name, kind, gate, ids, MapSpec(views, owner, len(ids), rows, reject_views, reject_rows)))
    # variants on the same map (entry_tp050 and entry_tp033) share its inputs; all maps share one pass
    keys = [(tuple(ids), kind) for _, kind, _, ids, _ in plans]
    distinct = {key: spec for key, (*_, spec) in zip(keys, plans, strict=True) if spec.n_nodes}
    computed = dict(zip(distinct, likelihood_inputs(descriptors, query_rows(descriptors, params),
                                                    list(distinct.values()), params), strict=True))
    out: dict[str, VariantResult] = {}
    for key, (name, kind, gate, ids, spec) in zip(keys, plans, strict=True):
        loc = localize(descriptors, spec.views, spec.owner, spec.n_nodes, params, gate, spec.reject_views,
                       np.asarray(ids), spec.view_rows, spec.reject_rows, computed.get(key))
        gaps = assignment_gaps(loc.query, loc.node, first, last) if len(first) else np.full(
            loc.query.shape[0], -1, np.int64)
        events, summary = summarize(loc.node, gaps, revisit_gap)
        out[name] = VariantResult(name, kind, gate, ids, loc, gaps, events, summary)
    return out
