"""Layer 4 evaluation against ground-truth lesion ids: the paper's identity table and score distributions.

GT enters here only, as an argument (track id -> GT lesion id); the scores it judges were computed
without it. The table re-classifies the SAME scores at each auto-merge threshold (reject fixed), so
the rows are comparable, as in the paper's Table (0.75 default, 0.5 adopted, 0.45, 0.40).

Definitions (paper): merged = auto-merge pairs; queue = review pairs; rejected = reject pairs
(including cannot-links); GT-mixed clusters = clusters (built from the auto-merges with the same
union-find and constraints as the pipeline) holding tracks of more than one GT lesion; purity =
same-lesion share of merged pairs (None when nothing merged); recall = merged same-lesion pairs / all
same-lesion pairs. Added: cluster_recall = same-lesion pairs that end up in one cluster (transitively)
/ all same-lesion pairs, and clusters per GT lesion (the paper's fragmentation 6/7/10/1/6)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from app.pipeline.identity.score import reclassify
from app.pipeline.identity.stage import apply_decisions
from app.pipeline.identity.types import IdentityParams, PairScore

PAPER_THRESHOLDS = (0.75, 0.5, 0.45, 0.4)


@dataclass
class GridRow:
    threshold: float
    merged: int
    queue: int
    rejected: int
    gt_mixed_clusters: int
    purity: float | None
    recall: float
    cluster_recall: float
    merged_same: int
    same_pairs: int
    clusters_per_lesion: dict[str, int] = field(default_factory=dict)
    # Auto-merge proposals the clustering accepted (a proposal that would join across a cannot-link or
    # rejection, checked over the whole cluster, is refused and goes to the physician as a conflict).
    accepted: int = 0
    accepted_purity: float | None = None
    accepted_recall: float = 0.0


@dataclass
class IdentityEvaluation:
    pairs: int
    same_pairs: int
    different_pairs: int
    reject_threshold: float
    table: list[GridRow]
    sweep: list[GridRow]
    best_pure: GridRow | None  # highest recall with purity 1.0 over the sweep (lowest such threshold on ties)
    distributions: dict[str, Any]
    best_pure_accepted: GridRow | None = None  # the same over accepted merges (no GT-mixed cluster)

    def to_dict(self) -> dict[str, Any]:
        return {
            "pairs": self.pairs, "same_pairs": self.same_pairs, "different_pairs": self.different_pairs,
            "reject_threshold": self.reject_threshold,
            "table": [asdict(r) for r in self.table], "sweep": [asdict(r) for r in self.sweep],
            "best_pure": asdict(self.best_pure) if self.best_pure else None,
            "best_pure_accepted": asdict(self.best_pure_accepted) if self.best_pure_accepted else None,
            "distributions": self.distributions,
        }


def _same(p: PairScore, gt: Mapping[int, Any]) -> bool:
    la, lb = gt.get(p.a), gt.get(p.b)
    return la is not None and la == lb


def grid_row(pairs: list[PairScore], gt: Mapping[int, Any], threshold: float, reject: float,
             track_ids: Iterable[int] | None = None, params: IdentityParams | None = None) -> GridRow:
    # `params` supplies the proposal rules other than the thresholds (the place-agreement levels).
    params = replace(params or IdentityParams(), merge_threshold=threshold, reject_threshold=min(reject, threshold))
    classified = reclassify(pairs, params)
    counts = Counter(p.proposal for p in classified)
    merged = [p for p in classified if p.proposal == "auto-merge"]
    merged_same = sum(_same(p, gt) for p in merged)
    same_pairs = sum(_same(p, gt) for p in classified)
    ids = set(track_ids) if track_ids is not None else {t for p in pairs for t in (p.a, p.b)}
    # The lesions the pipeline itself would make of these proposals (no physician decisions).
    clustering, _ = apply_decisions(ids, classified, params)
    mixed = 0
    per_lesion: Counter[str] = Counter()
    for les in clustering.lesions:
        labels = {gt.get(t) for t in les.tracks}
        mixed += len(labels) > 1
        for lab in labels:
            per_lesion[str(lab)] += 1
    accepted = [e for les in clustering.lesions for e in les.edges if e["source"] == "auto-merge"]
    accepted_same = sum(gt.get(e["a"]) is not None and gt.get(e["a"]) == gt.get(e["b"]) for e in accepted)
    co_clustered = sum(_same(p, gt) and clustering.track_lesion[p.a] == clustering.track_lesion[p.b]
                       for p in classified)
    return GridRow(
        threshold=float(threshold),
        merged=len(merged),
        queue=counts.get("review", 0),
        rejected=counts.get("reject", 0),
        gt_mixed_clusters=mixed,
        purity=(merged_same / len(merged)) if merged else None,
        recall=(merged_same / same_pairs) if same_pairs else 0.0,
        cluster_recall=(co_clustered / same_pairs) if same_pairs else 0.0,
        merged_same=merged_same,
        same_pairs=same_pairs,
        clusters_per_lesion=dict(sorted(per_lesion.items())),
        accepted=len(accepted),
        accepted_purity=(accepted_same / len(accepted)) if accepted else None,
        accepted_recall=(accepted_same / same_pairs) if same_pairs else 0.0,
    )


def score_distributions(pairs: list[PairScore], gt: Mapping[int, Any]) -> dict[str, Any]:
    """Per component (score, appearance, node, temporal): values of same- and different-lesion pairs."""
    out: dict[str, Any] = {}
    for name in ("score", "appearance", "node", "temporal"):
        groups: dict[str, list[float]] = {"same": [], "different": []}
        for p in pairs:
            v = p.score if name == "score" else p.components.get(name)
            if v is not None:
                groups["same" if _same(p, gt) else "different"].append(round(float(v), 6))
        out[name] = {
            g: {"values": vals, "median": float(np.median(vals)) if vals else None, "n": len(vals)}
            for g, vals in groups.items()
        }
    return out


def evaluate_identity(pairs: list[PairScore], gt: Mapping[int, Any], reject: float | None = None,
                      thresholds: Iterable[float] = PAPER_THRESHOLDS, sweep_step: float = 0.01,
                      track_ids: Iterable[int] | None = None,
                      params: IdentityParams | None = None) -> IdentityEvaluation:
    """`reject` None = the reject threshold of `params` (the default IdentityParams when None)."""
    pairs = list(pairs)
    if reject is None:
        reject = (params or IdentityParams()).reject_threshold
    ids = list(track_ids) if track_ids is not None else None
    table = [grid_row(pairs, gt, t, reject, ids, params) for t in thresholds]
    grid = np.round(np.arange(reject, 1.0 + 1e-9, sweep_step), 4)
    sweep = [grid_row(pairs, gt, float(t), reject, ids, params) for t in grid]
    pure = [r for r in sweep if r.merged and r.purity == 1.0]
    best = max(pure, key=lambda r: (r.recall, -r.threshold)) if pure else None
    pure_acc = [r for r in sweep if r.accepted and r.accepted_purity == 1.0 and r.gt_mixed_clusters == 0]
    best_acc = max(pure_acc, key=lambda r: (r.accepted_recall, -r.threshold)) if pure_acc else None
    same = sum(_same(p, gt) for p in pairs)
    return IdentityEvaluation(len(pairs), same, len(pairs) - same, reject, table, sweep, best,
                              score_distributions(pairs, gt), best_acc)


def format_table(rows: list[GridRow]) -> str:
    lines = ["auto-merge  merged  queue  rejected  gt-mixed  purity  recall  | accepted  acc-purity  acc-recall"
             "  cluster-recall  clusters/lesion"]
    for r in rows:
        purity = "-" if r.purity is None else f"{r.purity:.4f}"
        acc_p = "-" if r.accepted_purity is None else f"{r.accepted_purity:.4f}"
        per = "/".join(str(v) for v in r.clusters_per_lesion.values())
        lines.append(f"{r.threshold:<10.2f}  {r.merged:>6}  {r.queue:>5}  {r.rejected:>8}  {r.gt_mixed_clusters:>8}"
                     f"  {purity:>6}  {r.recall:.4f}  | {r.accepted:>8}  {acc_p:>10}  {r.accepted_recall:>10.4f}"
                     f"  {r.cluster_recall:>14.4f}  {per}")
    return "\n".join(lines)


def plot_identity(evaluation: IdentityEvaluation, path: Path, merge_threshold: float | None = None) -> Path:
    """One PNG: score and appearance distributions (same vs different lesion) and the threshold sweep,
    with the reject and auto-merge thresholds marked (`merge_threshold` None = IdentityParams' default)."""
    if merge_threshold is None:
        merge_threshold = IdentityParams().merge_threshold
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    bins = np.linspace(0, 1, 41)
    for ax, name in zip(axes[:2], ("score", "appearance"), strict=True):
        d = evaluation.distributions[name]
        for group, colour in (("same", "#2ca02c"), ("different", "#7f7f7f")):
            vals = d[group]["values"]
            if vals:
                ax.hist(vals, bins=bins, alpha=0.6, color=colour, label=f"{group} lesion ({len(vals)})")
                ax.axvline(d[group]["median"], color=colour, linestyle=":")
        for t in (evaluation.reject_threshold, merge_threshold):
            ax.axvline(t, color="#d55e00", linestyle="--")
        ax.set_title(f"{name} (pairs)")
        ax.legend(fontsize=8)
    ax = axes[2]
    th = [r.threshold for r in evaluation.sweep]
    ax.bar(th, [r.merged for r in evaluation.sweep], width=0.008, color="#bbbbbb", label="merged pairs")
    ax2 = ax.twinx()
    ax2.plot(th, [np.nan if r.purity is None else r.purity for r in evaluation.sweep], label="purity")
    ax2.plot(th, [r.recall for r in evaluation.sweep], label="same-lesion recall")
    ax2.set_ylim(0, 1.05)
    ax2.axvline(merge_threshold, color="#d55e00", linestyle="--")
    ax.set_xlabel("auto-merge threshold")
    ax2.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
