"""Scoring a link of two app.synth examinations of one colon against their ground truth.

Place: both truth files measure arc length along the same centreline (docs/synth-format.md, "A second
examination"), so B's frame q localized at A's node n is correct when q's arc length lies within
`tolerance` of the arc-length interval of n's views in A, the rule of app/evaluation/topology.py.
Queries are B's withdrawal and re-pass frames; those no node of A's entry map covers within the tolerance leave the
recall denominator (ColonMapper's GT 'N').

Identity: a cross pair (A lesion, B lesion) is the same lesion when the GT unique ids of their tracks
agree (a lesion whose tracks carry two ids counts by its majority). Purity = same / auto-merged,
recall = same auto-merged / same pairs, queued = same pairs in review, rejected = same pairs rejected."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np

from app.evaluation.topology import node_arc_spans


def place_scores(frame_node: np.ndarray, stride_b: int, topology_a: dict[str, Any], map_nodes: list[int],
                 arc_a: np.ndarray, arc_b: np.ndarray, returning_b: np.ndarray, tolerance: float) -> dict[str, Any]:
    """Precision and recall of B's returning registry frames localized against `map_nodes` of A."""
    frame_node = np.asarray(frame_node, np.int64)
    frames = np.arange(frame_node.size) * stride_b
    keep = np.asarray(returning_b, bool)[frames]
    node, q_arc = frame_node[keep], np.asarray(arc_b, np.float64)[frames[keep]]
    lo, hi = node_arc_spans(topology_a, np.asarray(arc_a, np.float64))
    dist = np.maximum(0.0, np.maximum(lo[None, :] - q_arc[:, None], q_arc[:, None] - hi[None, :]))
    in_map = np.zeros(lo.size, bool)
    in_map[np.asarray(map_nodes, np.int64)] = True
    covered = ((dist <= tolerance) & in_map[None, :]).any(axis=1)
    loc = node >= 0
    correct = np.zeros(node.size, bool)
    correct[loc] = dist[np.flatnonzero(loc), node[loc]] <= tolerance
    n_loc, n_cov = int(loc.sum()), int(covered.sum())
    return {"tolerance_mm": tolerance, "queries": int(node.size), "covered": n_cov, "localized": n_loc,
            "correct": int(correct.sum()),
            "precision": float(correct.sum()) / n_loc if n_loc else float("nan"),
            "recall": float((correct & covered).sum()) / n_cov if n_cov else float("nan")}


def majority(uids: list[str]) -> str | None:
    return Counter(uids).most_common(1)[0][0] if uids else None


def identity_scores(pairs: list[dict[str, Any]], gt_a: Mapping[int, str | None], gt_b: Mapping[int, str | None]
                    ) -> dict[str, Any]:
    """`pairs`: cross pairs as dicts with `a`, `b` (lesion ids) and `proposal`; gt_*: lesion id -> GT uid."""
    same = [p for p in pairs if gt_a.get(p["a"]) is not None and gt_a.get(p["a"]) == gt_b.get(p["b"])]
    merged = [p for p in pairs if p["proposal"] == "auto-merge"]
    merged_same = [p for p in merged if p in same]
    queued = [p for p in pairs if p["proposal"] == "review"]
    true_pairs = len({gt_a[p["a"]] for p in same})
    return {
        "pairs": len(pairs), "same_pairs": len(same), "true_lesions_in_both": true_pairs,
        "auto_merged": len(merged), "auto_merged_same": len(merged_same),
        "purity": len(merged_same) / len(merged) if merged else float("nan"),
        "recall": len(merged_same) / len(same) if same else float("nan"),
        "queue": len(queued), "queued_same": sum(1 for p in queued if p in same),
        "merged_or_queued": (len(merged_same) + sum(1 for p in queued if p in same)) / len(same) if same else float("nan"),
        "same_rejected": sum(1 for p in same if p["proposal"] == "reject"),
    }
