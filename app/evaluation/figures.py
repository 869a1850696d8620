"""The paper's quantitative figures as PNG, drawn from the run's documents and the evaluation sections
(`report.py`). matplotlib is imported inside each function, with the Agg backend (no display)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

VERMILLION = "#d55e00"
GREEN = "#009e73"
GREY = "#8c8c8c"
BLUE = "#0072b2"
ORANGE = "#e69f00"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _integer_axis(axis: Any) -> None:
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(integer=True))


def _save(fig: Any, path: Path) -> Path:
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def assignment_plot(topology_doc: dict[str, Any], path: Path, variant: str | None = None) -> Path:
    """Frame -> entry-map node over the procedure; entry cut dashed; revisit events in vermillion."""
    plt = _plt()
    name = variant or topology_doc.get("adopted_variant", "entry_tp050")
    v = topology_doc["variants"][name]
    a = v["assignments"]
    frames = np.asarray(a["video_frame"], float)
    node = np.array([np.nan if n is None else n for n in a["node"]], float)
    ev = v["revisit_events"]
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.scatter(frames, node, s=4, color=BLUE, label=f"assigned ({np.isfinite(node).sum()} of {node.size} queries)")
    if ev["video_frame"]:
        ax.scatter(ev["video_frame"], ev["node"], s=9, color=VERMILLION,
                   label=f"revisit (gap > {ev['gap_threshold']}): {len(ev['video_frame'])}")
    ax.axvline(topology_doc["entry_cut"]["video_frame"], color="k", linestyle="--",
               label=f"entry cut ({topology_doc['entry_cut']['source']})")
    ax.set_xlabel("video frame")
    ax.set_ylabel("entry-map node")
    _integer_axis(ax.yaxis)
    ax.set_title(f"Frame-to-node assignment ({name})")
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path)


def node_growth_plot(topology_doc: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    g = topology_doc["node_growth"]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.step(g["video_frame"], g["nodes"], where="post", color=BLUE)
    ax.axvline(topology_doc["entry_cut"]["video_frame"], color="k", linestyle="--", label="entry cut")
    ax.set_xlabel("video frame")
    ax.set_ylabel("nodes")
    _integer_axis(ax.yaxis)
    ax.set_title(f"Forward-only node growth (mapping revisits: {topology_doc['mapping']['revisits']})")
    ax.legend(fontsize=8)
    return _save(fig, path)


def variant_sweep_plot(revisit: dict[str, Any], path: Path) -> Path:
    """Revisit events and localized fraction per variant (entry vs full map, gates 0.33 / 0.50); the
    adopted configuration in a grey band."""
    plt = _plt()
    rows = [r for r in revisit["rows"] if r["variant"] != "mapping"]
    order = {"entry": 0, "full": 1}
    rows.sort(key=lambda r: (order.get(r.get("map"), 2), -(r.get("gate") or 0)))
    labels = [f"{r.get('map')} map\ngate {r.get('gate'):.2f}" + ("" if r.get("stored", True) else "\n(relocalized)")
              for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, r in enumerate(rows):
        if r["variant"] == revisit["adopted_variant"]:
            ax.axvspan(i - 0.45, i + 0.45, color="#dddddd", zorder=0)
    bars = ax.bar(x, [r["events"] for r in rows], color=[BLUE if r.get("map") == "entry" else ORANGE for r in rows],
                  width=0.6, zorder=2)
    for b, r in zip(bars, rows, strict=True):
        ax.annotate(str(r["events"]), (b.get_x() + b.get_width() / 2, b.get_height()), ha="center", va="bottom",
                    fontsize=8)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel(f"revisit events (gap > {revisit['gap_threshold_registry_frames']})")
    ax2 = ax.twinx()
    ax2.plot(x, [r["localized_fraction"] for r in rows], "o-", color="k", label="localized fraction")
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("localized fraction")
    ax2.legend(fontsize=8, loc="upper right")
    ax.set_title("Revisit-detection variants (grey: adopted)")
    return _save(fig, path)


def threshold_grid_plot(identity: dict[str, Any], path: Path) -> Path:
    """Auto-merged pairs (bars) and GT purity / same-lesion recall (lines) over the fine sweep; the
    paper's grid thresholds marked."""
    plt = _plt()
    sweep = identity["sweep"]
    th = np.array([r["threshold"] for r in sweep])
    step = float(np.min(np.diff(th))) if th.size > 1 else 0.01
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(th, [r["merged"] for r in sweep], width=step * 0.8, color="#bbbbbb", label="auto-merged pairs")
    ax.set_xlabel("auto-merge threshold")
    ax.set_ylabel("auto-merged pairs")
    ax.set_ylim(0, max(1, max((r["merged"] for r in sweep), default=0)) * 1.1)
    _integer_axis(ax.yaxis)
    if not any(r["merged"] for r in sweep):
        ax.text(0.5, 0.5, "no pair scores at or above the reject threshold", transform=ax.transAxes,
                ha="center", color=GREY)
    ax2 = ax.twinx()
    ax2.plot(th, [np.nan if r["purity"] is None else r["purity"] for r in sweep], color=GREEN, label="purity")
    ax2.plot(th, [r["recall"] for r in sweep], color=BLUE, label="same-lesion recall")
    for r in identity["table"]:
        ax2.axvline(r["threshold"], color=GREY, linestyle=":", linewidth=0.8)
    ax2.axvline(identity["adopted_threshold"], color=VERMILLION, linestyle="--", label="adopted")
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("purity / recall")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, fontsize=8, loc="center right")
    ax.set_title(f"Auto-merge threshold grid ({identity['pairs']} pairs, reject {identity['reject_threshold']})")
    return _save(fig, path)


def score_distributions_plot(identity: dict[str, Any], path: Path) -> Path:
    """Final score (a) and appearance component (b) for same- vs different-lesion pairs, medians dotted,
    reject and auto-merge thresholds dashed."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    bins = np.linspace(0, 1, 41)
    for ax, comp, tag in zip(axes, ("score", "appearance"), ("(a) final score", "(b) appearance"), strict=True):
        d = identity["distributions"][comp]
        for group, colour in (("same", GREEN), ("different", GREY)):
            vals = d[group]["values"]
            if vals:
                ax.hist(vals, bins=bins, alpha=0.6, color=colour, label=f"{group} lesion ({len(vals)})")
                ax.axvline(d[group]["median"], color=colour, linestyle=":", linewidth=1.5,
                           label=f"median {d[group]['median']:.3f}")
        for t, what in ((identity["reject_threshold"], "reject"), (identity["adopted_threshold"], "auto-merge")):
            ax.axvline(t, color=VERMILLION, linestyle="--", label=f"{what} {t:g}")
        ax.set_title(tag)
        ax.set_xlabel("value")
        ax.set_ylabel("pairs")
        ax.legend(fontsize=8)
    return _save(fig, path)


def depth_metrics_plot(depth: dict[str, Any], path: Path) -> Path:
    """(a) AbsRel, (b) RMSE (mm), (c) δ<1.25: bars per video and overall, one colour per engine/baseline."""
    plt = _plt()
    methods = list(depth["methods"])
    videos = list(next(iter(depth["methods"].values()))["videos"]) if methods else []
    groups = [*videos, "overall"]
    colours = [BLUE, ORANGE, GREY, GREEN, VERMILLION]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    x = np.arange(len(groups))
    w = 0.8 / max(1, len(methods))
    for ax, metric, title in zip(axes, ("absrel", "rmse_mm", "delta125"), ("(a) AbsRel", "(b) RMSE (mm)",
                                                                       "(c) δ<1.25"), strict=True):
        for k, m in enumerate(methods):
            body = depth["methods"][m]
            vals = [body["videos"].get(v, {}).get(metric) for v in videos] + [body["overall"].get(metric)]
            ax.bar(x + (k - (len(methods) - 1) / 2) * w, [np.nan if v is None else v for v in vals], width=w,
                   color=colours[k % len(colours)], label=m)
        ax.set_xticks(x, groups, rotation=30, ha="right", fontsize=8)
        ax.set_title(title)
    axes[2].set_ylim(0, 1.0)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Depth, {depth['protocol']['frames_per_video']} frames per video, per-frame median scaling; "
                 "overall = mean of per-video medians", fontsize=9)
    return _save(fig, path)


def quality_flags_plot(quality: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    names = ["clean", *quality["counts"].keys()]
    vals = [quality["clean"], *quality["counts"].values()]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    bars = ax.bar(names, vals, color=[GREEN] + [VERMILLION] * (len(names) - 1))
    for b, v in zip(bars, vals, strict=True):
        ax.annotate(str(v), (b.get_x() + b.get_width() / 2, b.get_height()), ha="center", va="bottom", fontsize=8)
    ax.set_ylabel("tracks")
    ax.set_title(f"Track quality flags ({quality['tracks']} tracks; a track may carry several)")
    return _save(fig, path)


# name -> (section it needs, drawing function taking (section or document, path))
FIGURES: dict[str, tuple[str, Callable[..., Path]]] = {
    "assignment": ("topology_doc", assignment_plot),
    "node_growth": ("topology_doc", node_growth_plot),
    "variant_sweep": ("revisit", variant_sweep_plot),
    "threshold_grid": ("identity", threshold_grid_plot),
    "score_distributions": ("identity", score_distributions_plot),
    "depth_metrics": ("depth", depth_metrics_plot),
    "quality_flags": ("quality", quality_flags_plot),
}


def write_figures(sources: dict[str, Any], out_dir: Path) -> dict[str, str]:
    """Every figure whose source is present (a section with `skipped` counts as absent)."""
    written = {}
    for name, (source, fn) in FIGURES.items():
        src = sources.get(source)
        if src is None or (isinstance(src, dict) and "skipped" in src):
            continue
        written[name] = str(fn(src, Path(out_dir) / f"{name}.png"))
    return written
