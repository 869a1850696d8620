"""Revisit events: a frame-to-node assignment whose temporal gap exceeds `gap` registry frames, and the
per-variant summary that forms the paper's revisit table."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def assignment_gaps(query: np.ndarray, node: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Registry frames between each query and the span [first, last] of its node (0 inside; -1 unassigned)."""
    gaps = np.full(query.shape[0], -1, np.int64)
    ok = node >= 0
    f, l_ = first[node[ok]], last[node[ok]]
    q = query[ok]
    gaps[ok] = np.where(q < f, f - q, np.where(q > l_, q - l_, 0))
    return gaps


@dataclass
class RevisitSummary:
    localized_fraction: float
    events: int
    distinct_nodes: int
    max_gap: int
    queries: int

    def to_json(self) -> dict[str, Any]:
        return {"localized_fraction": round(self.localized_fraction, 4), "events": self.events,
                "distinct_revisit_nodes": self.distinct_nodes, "max_gap": self.max_gap,
                "queries": self.queries}


def summarize(node: np.ndarray, gaps: np.ndarray, gap: int) -> tuple[np.ndarray, RevisitSummary]:
    """Boolean event flag per query and the summary."""
    events = gaps > gap
    q = node.shape[0]
    summary = RevisitSummary(
        localized_fraction=float((node >= 0).mean()) if q else 0.0,
        events=int(events.sum()),
        distinct_nodes=int(np.unique(node[events]).size),
        max_gap=int(gaps.max()) if q and (node >= 0).any() else 0,
        queries=q,
    )
    return events, summary


def event_runs(query: np.ndarray, events: np.ndarray, node: np.ndarray) -> list[dict[str, int]]:
    """Consecutive event queries grouped into episodes (what a reviewer scrolls through)."""
    runs: list[dict[str, int]] = []
    idx = np.flatnonzero(events)
    if idx.size == 0:
        return runs
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    for part in np.split(idx, breaks):
        nodes = node[part]
        runs.append({"first_registry": int(query[part[0]]), "last_registry": int(query[part[-1]]),
                     "queries": int(part.size), "node_min": int(nodes.min()), "node_max": int(nodes.max())})
    return runs
