"""Layer 1 evaluation against ground-truth place (arc length along the colon per video frame).

Ground truth comes in as arrays, never from inside a decision module.

A localization of query frame q at node n is correct when q's true arc length lies within
`tolerance` of the arc-length interval spanned by n's views: dist(arc[q], [min arc(views), max arc(views)])
<= tolerance. (A node is a stretch of colon, not a point; the tolerance absorbs the fact that a view
sees wall some distance ahead of the camera.) Queries whose place no node of the map covers within the
tolerance are 'N' in the ColonMapper sense and leave the recall denominator.

Re-passes: query q is a true re-pass when some node of the variant's map covers q's place (within the
tolerance) and lies more than revisit_gap registry frames away in time. A revisit event is found when
it is correct; event precision = correct events / events, re-pass recall = found / true re-passes.

Returning frames (optional `returning` flag per video frame, e.g. truth.phase != "insertion"): the
same precision and recall restricted to the withdrawal and re-pass queries, as ColonMapper scores its
withdrawal against the entry map. Insertion queries are the map's own frames and would flatter the
totals; the returning ones are what localization is for. Recall's denominator is again the returning
queries whose place the map covers (GT 'N' skipped)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass
class LocalizationScores:
    variant: str
    tolerance: float
    queries: int
    covered: int
    localized: int
    correct: int
    precision: float
    recall: float
    events: int
    correct_events: int
    event_precision: float
    true_repasses: int
    found_repasses: int
    repass_recall: float
    repass_episodes: int
    found_episodes: int
    returning_queries: int = 0
    returning_covered: int = 0
    returning_localized: int = 0
    returning_correct: int = 0
    returning_precision: float = float("nan")
    returning_recall: float = float("nan")

    def to_json(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def node_arc_spans(doc: dict[str, Any], arc_length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([arc_length[n["view_frames"]].min() for n in doc["nodes"]], np.float64)
    hi = np.array([arc_length[n["view_frames"]].max() for n in doc["nodes"]], np.float64)
    return lo, hi


def _episodes(flags: np.ndarray) -> list[np.ndarray]:
    idx = np.flatnonzero(flags)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def evaluate_variant(doc: dict[str, Any], variant: str, arc_length: np.ndarray, tolerance: float,
                     returning: np.ndarray | None = None) -> LocalizationScores:
    arc_length = np.asarray(arc_length, np.float64)
    v = doc["variants"][variant]
    gap_threshold = int(v["revisit_events"]["gap_threshold"])
    a = v["assignments"]
    frames = np.asarray(a["video_frame"], np.int64)
    reg = np.asarray(a["registry_index"], np.int64)
    node = np.array([-1 if n is None else n for n in a["node"]], np.int64)
    lo, hi = node_arc_spans(doc, arc_length)
    first = np.array([n["first_registry"] for n in doc["nodes"]], np.int64)
    last = np.array([n["last_registry"] for n in doc["nodes"]], np.int64)
    in_map = np.zeros(len(doc["nodes"]), bool)
    if doc["nodes"]:
        in_map[np.array(sorted(set(doc["nodes"][i]["id"] for i in _map_ids(doc, v))), np.int64)] = True

    q_arc = arc_length[frames]
    dist = np.maximum(0.0, np.maximum(lo[None, :] - q_arc[:, None], q_arc[:, None] - hi[None, :]))
    near = (dist <= tolerance) & in_map[None, :]
    tgap = np.where(reg[:, None] < first[None, :], first[None, :] - reg[:, None],
                    np.where(reg[:, None] > last[None, :], reg[:, None] - last[None, :], 0))
    covered = near.any(axis=1)
    repass = (near & (tgap > gap_threshold)).any(axis=1)

    loc = node >= 0
    correct = np.zeros(node.size, bool)
    correct[loc] = dist[np.flatnonzero(loc), node[loc]] <= tolerance
    gaps = np.zeros(node.size, np.int64)
    gaps[loc] = tgap[np.flatnonzero(loc), node[loc]]
    events = loc & (gaps > gap_threshold)
    found = events & correct & repass
    episodes = _episodes(repass)
    found_eps = sum(1 for e in episodes if found[e].any())

    def ratio(a_: int, b_: int) -> float:
        return float(a_) / b_ if b_ else float("nan")

    ret: dict[str, Any] = {}
    if returning is not None:
        r = np.asarray(returning, bool)[frames]
        rc, rl = r & covered, r & loc
        ret = dict(returning_queries=int(r.sum()), returning_covered=int(rc.sum()),
                   returning_localized=int(rl.sum()), returning_correct=int((rl & correct).sum()),
                   returning_precision=ratio(int((rl & correct).sum()), int(rl.sum())),
                   returning_recall=ratio(int((rc & correct).sum()), int(rc.sum())))
    return LocalizationScores(
        variant=variant, tolerance=float(tolerance), queries=int(node.size), covered=int(covered.sum()),
        localized=int(loc.sum()), correct=int(correct.sum()),
        precision=ratio(int(correct.sum()), int(loc.sum())),
        recall=ratio(int((correct & covered).sum()), int(covered.sum())),
        events=int(events.sum()), correct_events=int((events & correct).sum()),
        event_precision=ratio(int((events & correct).sum()), int(events.sum())),
        true_repasses=int(repass.sum()), found_repasses=int(found.sum()),
        repass_recall=ratio(int(found.sum()), int(repass.sum())),
        repass_episodes=len(episodes), found_episodes=found_eps, **ret,
    )


def _map_ids(doc: dict[str, Any], v: dict[str, Any]) -> list[int]:
    """Node positions of a variant's map: entry maps hold the nodes started before the cut."""
    cut = doc["entry_cut"]["registry_index"]
    if v["map"] == "entry":
        return [i for i, n in enumerate(doc["nodes"]) if n["first_registry"] < cut]
    return list(range(len(doc["nodes"])))


def evaluate_topology(doc: dict[str, Any], arc_length: np.ndarray, tolerance: float,
                      returning: np.ndarray | None = None) -> dict[str, Any]:
    """Scores of every variant of a topology.json document, plus the mapping-only revisit count."""
    table = [evaluate_variant(doc, name, arc_length, tolerance, returning).to_json() for name in doc["variants"]]
    return {"tolerance": tolerance, "mapping_revisits": doc["mapping"]["revisits"], "variants": table}


def format_table(report: dict[str, Any]) -> str:
    cols = ["variant", "localized", "precision", "recall", "returning_precision", "returning_recall",
            "events", "event_precision", "true_repasses", "repass_recall", "found_episodes", "repass_episodes"]
    lines = [" | ".join(cols)]
    for row in report["variants"]:
        lines.append(" | ".join(str(row[c]) for c in cols))
    return "\n".join(lines)
