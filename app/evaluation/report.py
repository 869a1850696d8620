"""The paper's tables for one run directory, scored against synthetic ground truth.

Inputs are the run's JSON documents (dicts, as `lesionmap analyze` writes them) and ground truth as
arrays (`GroundTruth`); nothing here reads files or feeds back into a pipeline decision. Each section
calls the layer's own evaluation function (`evaluate/topology.py`, `tracking.py`, `identity.py`,
`depth.py`) and only adds what the paper's tables need on top: the mapping-only row, the GT lesion of
each track (for identity), the track-quality counts, and the Markdown rendering."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from app.evaluation.identity import PAPER_THRESHOLDS, evaluate_identity
from app.evaluation.topology import evaluate_variant
from app.evaluation.tracking import appearances, box_iou, evaluate_tracks, seeded_coverage
from app.pipeline.identity.types import IdentityParams

Box = tuple[float, float, float, float]

# Variant names of the sweep figure: map kind x gate. Layer 1 stores three of them; the fourth
# (full map, gate 0.33) is re-localized here from the stored descriptors when they are present.
SWEEP = {"entry_tp050": ("entry", 0.5), "entry_tp033": ("entry", 0.33),
         "full_tp050": ("full", 0.5), "full_tp033": ("full", 0.33)}
QUALITY_FLAGS = ("blur", "washing", "drift", "local3d")


@dataclass(frozen=True)
class EvaluationParams:
    # A localization is correct when the query's true arc length lies within this many mm of the
    # arc-length span of the node's views (a node is a stretch of colon; a view sees wall ahead).
    arc_tolerance_mm: float = 25.0
    # The adopted variant is also scored at these tolerances, to show how much the figures depend on it.
    tolerance_sweep_mm: tuple[float, ...] = (10.0, 25.0, 50.0, 100.0)
    identity_thresholds: tuple[float, ...] = PAPER_THRESHOLDS
    identity_sweep_step: float = 0.01
    depth_frames: int = 32          # paper: 32 linearly spaced frames per video
    depth_on: str = "tracks"        # "tracks": each track's visible interval is a video; "procedure"; "none"
    depth_max_tracks: int = 6       # the longest tracks, to bound the run time

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class GroundTruth:
    """What evaluation needs of a synthetic procedure, as arrays (see `from_truth`)."""

    arc_length: np.ndarray                          # (frames,) mm along the colon per video frame
    boxes: dict[int, list[tuple[str, Box]]]         # video frame -> [(lesion id, box)]
    lesion_ids: list[str]
    frame_count: int
    insertion_end: int | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    returning: np.ndarray | None = None             # (frames,) bool: withdrawal or re-pass (not insertion)

    @staticmethod
    def from_truth(truth: Any) -> GroundTruth:
        return GroundTruth(
            arc_length=np.asarray(truth.arc_length, np.float64),
            boxes={i: truth.boxes(i) for i in range(truth.frame_count)},
            lesion_ids=list(truth.lesion_ids), frame_count=int(truth.frame_count),
            insertion_end=int(truth.insertion_end),
            meta={"root": str(truth.root), "config": truth.manifest.get("config")},
            returning=np.asarray(truth.phase) != "insertion")

    def boxes_on(self, frames: Sequence[int]) -> dict[int, list[tuple[str, Box]]]:
        return {int(f): self.boxes.get(int(f), []) for f in frames}


def json_ready(x: Any) -> Any:
    """NaN / inf -> None (strict JSON), numpy scalars and arrays -> Python, tuples -> lists."""
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_ready(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _r(x: Any, nd: int = 4) -> Any:
    if isinstance(x, float | np.floating):
        return None if not np.isfinite(x) else round(float(x), nd)
    return x


# ---- Layer 1 ------------------------------------------------------------------------------------------

def sweep_variants(topology_doc: dict[str, Any], descriptors: np.ndarray | None) -> dict[str, Any]:
    """topology_doc's variants plus the sweep variants it lacks, re-localized from `descriptors` with
    the run's own params (no ground truth involved). Without descriptors only the stored ones."""
    out = dict(topology_doc["variants"])
    missing = {k: v for k, v in SWEEP.items() if k not in out}
    if not missing or descriptors is None:
        return out
    from app.pipeline.topology import TopologyParams, load_node_map, relocalize

    params = TopologyParams.from_json(topology_doc["params"])
    gap = int(topology_doc["params"]["revisit_gap"])
    res = relocalize(descriptors, load_node_map(topology_doc), int(topology_doc["entry_cut"]["registry_index"]),
                     params.localization, gap, variants=missing)
    for name, v in res.items():
        out[name] = {**v.to_json(int(topology_doc["stride"]), gap), "computed_by": "evaluate (relocalize)"}
    return out


def revisit_section(topology_doc: dict[str, Any], gt: GroundTruth, params: EvaluationParams,
                    descriptors: np.ndarray | None = None) -> dict[str, Any]:
    """The paper's revisit table (mapping-only row + one row per variant) with localization precision
    / recall and re-pass recall against GT arc length."""
    variants = sweep_variants(topology_doc, descriptors)
    doc = {**topology_doc, "variants": variants}
    gap = int(topology_doc["params"]["revisit_gap"])
    rows = [{"method": "mapping only", "variant": "mapping", "localized_fraction": None,
             "events": int(topology_doc["mapping"]["revisits"]),
             # Mapping assigns each frame to the current proto-node only; a revisit node would need a
             # frame put back into an earlier node, which is exactly what `mapping.revisits` counts.
             "distinct_revisit_nodes": 0 if int(topology_doc["mapping"]["revisits"]) == 0 else None,
             "max_gap": None, "map_nodes": len(topology_doc["nodes"]), "gate": None}]
    loc = []
    for name, v in variants.items():
        s = v["summary"]
        rows.append({"method": name, "variant": name, "localized_fraction": s["localized_fraction"],
                     "events": s["events"], "distinct_revisit_nodes": s["distinct_revisit_nodes"],
                     "max_gap": s["max_gap"], "map_nodes": v.get("map_nodes"), "map": v.get("map"),
                     "gate": v.get("gate"), "stored": "computed_by" not in v})
        loc.append(evaluate_variant(doc, name, gt.arc_length, params.arc_tolerance_mm, gt.returning).to_json())
    adopted = topology_doc.get("adopted_variant")
    sweep = [evaluate_variant(doc, adopted, gt.arc_length, tol, gt.returning).to_json()
             for tol in params.tolerance_sweep_mm] if adopted in variants else []
    return {"gap_threshold_registry_frames": gap, "arc_tolerance_mm": params.arc_tolerance_mm,
            "adopted_variant": topology_doc.get("adopted_variant"), "nodes": len(topology_doc["nodes"]),
            "rejected": len(topology_doc.get("rejected", [])), "entry_cut": topology_doc["entry_cut"],
            "stride": int(topology_doc["stride"]), "rows": rows, "localization": loc, "tolerance_sweep": sweep}


# ---- Layer 2 ------------------------------------------------------------------------------------------

def gt_frames_for(tracks: Sequence[dict[str, Any]], stride: int, frame_count: int) -> list[int]:
    """The registry grid plus every frame a track visits off the grid (a prompt may sit off-grid)."""
    frames = set(range(0, frame_count, max(1, stride)))
    for t in tracks:
        frames.update(int(f["frame"]) for f in t["frames"] if 0 <= int(f["frame"]) < frame_count)
    return sorted(frames)


def tracking_section(tracks_doc: dict[str, Any], gt: GroundTruth, observation_gap: int | None = None
                     ) -> dict[str, Any]:
    """Layer 2 table; per_track[i]["lesion"] is the GT lesion the track overlaps most (summed box IoU).

    Coverage is reported per appearance = one GT observation (box gaps up to `observation_gap` frames,
    default the generator's `observation_gap_frames`, do not split it, as in the VOC seeding); the
    layer's own stricter split (any gap over the stride) stays under `coverage_strict`."""
    tracks = tracks_doc["tracks"]
    stride = int(tracks_doc.get("stride", 1))
    if observation_gap is None:
        observation_gap = int((gt.meta.get("config") or {}).get("observation_gap_frames", 3))
    boxes = gt.boxes_on(gt_frames_for(tracks, stride, gt.frame_count))
    rep = evaluate_tracks(tracks, boxes, stride).to_json()
    lesions = [p["lesion"] for p in rep["per_track"]]
    cov = appearance_coverage(tracks, lesions, boxes, stride, max(stride, observation_gap))
    flat = [a["covered"] for runs in cov.values() for a in runs]
    visible = [les for les in gt.lesion_ids if les in cov]
    per_track = []
    for p, t in zip(rep["per_track"], tracks, strict=True):
        seeded = None
        pf = (t.get("prompt") or {}).get("frame")
        if p["lesion"] is not None and pf is not None:
            run = next((a for a in cov.get(p["lesion"], []) if a["first"] <= pf <= a["last"]), None)
            if run is not None:
                frames = [f for f in boxes if run["first"] <= f <= run["last"]
                          and any(lid == p["lesion"] for lid, _ in boxes[f])]
                seeded = _r(seeded_coverage(t, boxes, p["lesion"], frames))
        per_track.append({**p, "mean_iou": _r(p["mean_iou"]), "prompt_lesion": prompt_lesion(t, gt),
                          "seeded_appearance_coverage": seeded})
    seeded_all = [p["seeded_appearance_coverage"] for p in per_track if p["seeded_appearance_coverage"] is not None]
    return {
        "stride": stride, "observation_gap_frames": observation_gap, "tracks": rep["tracks"],
        "tracked_frames": rep["tracked_frames"],
        "mean_iou": _r(rep["mean_iou"]), "median_iou": _r(rep["median_iou"]),
        "outside_gt_fraction": _r(rep["outside_gt_fraction"]), "drift_frames": rep["drift_frames"],
        "gt_lesions_visible": len(visible),
        "gt_lesions_tracked": sum(1 for les in visible if rep["tracks_per_lesion"].get(les)),
        "appearances": len(flat), "mean_appearance_coverage": _r(float(np.mean(flat))) if flat else None,
        "appearances_covered_80": sum(c >= 0.8 for c in flat),
        "seeded_appearances": len(seeded_all),
        "seeded_appearances_covered_80": sum(c >= 0.8 for c in seeded_all),
        "tracks_per_lesion": {les: rep["tracks_per_lesion"].get(les, 0) for les in visible},
        "coverage": {les: [a["covered"] for a in runs] for les, runs in cov.items()},
        "appearance_runs": cov,
        "coverage_strict": {les: [_r(c) for c in runs] for les, runs in rep["coverage"].items()},
        "unattributed_tracks": sum(1 for p in per_track if p["lesion"] is None),
        "attribution_differs_from_prompt": sum(1 for p in per_track if p["lesion"] != p["prompt_lesion"]),
        "per_track": per_track,
    }


def appearance_coverage(tracks: Sequence[dict[str, Any]], lesion_of: Sequence[str | None],
                        boxes: Mapping[int, Sequence[tuple[str, Box]]], stride: int, max_gap: int
                        ) -> dict[str, list[dict[str, Any]]]:
    """Per GT lesion and appearance: its frame span, visible frames and the share of them where a track
    attributed to that lesion has a box overlapping the lesion's box (the same rule as evaluate_tracks,
    with appearances split only at gaps over max_gap)."""
    covered: dict[str, set[int]] = {}
    for t, les in zip(tracks, lesion_of, strict=True):
        if les is None:
            continue
        for f in t["frames"]:
            if f["outside"]:
                continue
            fr = int(f["frame"])
            if any(lid == les and box_iou(tuple(f["box"]), g) > 0 for lid, g in boxes.get(fr, ())):
                covered.setdefault(les, set()).add(fr)
    out = {}
    for les, runs in appearances(boxes, stride, max_gap=max_gap).items():
        hit = covered.get(str(les), set()) | covered.get(les, set())
        out[str(les)] = [{"first": run[0], "last": run[-1], "frames": len(run),
                          "covered": _r(len(hit & set(run)) / len(run))} for run in runs]
    return out


def prompt_lesion(track: dict[str, Any], gt: GroundTruth) -> str | None:
    """The GT lesion whose box on the prompt frame overlaps the prompt box most (a diagnostic: when it
    differs from the track's attribution, the track moved onto another lesion)."""
    p = track.get("prompt") or {}
    if "frame" not in p or "box" not in p:
        return None
    best = max(((box_iou(tuple(p["box"]), b), les) for les, b in gt.boxes.get(int(p["frame"]), [])), default=(0.0, None))
    return best[1] if best[0] > 0 else None


def track_lesions(tracking: dict[str, Any]) -> dict[int, str]:
    """track id -> GT lesion id, from the tracking section's IoU attribution (unattributed left out)."""
    return {int(p["track"]): p["lesion"] for p in tracking["per_track"] if p["lesion"] is not None}


# ---- Layer 4 ------------------------------------------------------------------------------------------

def pairs_from_json(pairs: Sequence[dict[str, Any]]) -> list[Any]:
    from app.pipeline.identity.types import PairScore

    names = {f.name for f in fields(PairScore)}
    out = []
    for d in pairs:
        kw = {k: v for k, v in d.items() if k in names}
        if kw.get("views") is not None:
            kw["views"] = tuple(kw["views"])
        out.append(PairScore(**kw))
    return out


def identity_section(identity_doc: dict[str, Any], lesion_of_track: Mapping[int, str],
                     params: EvaluationParams) -> dict[str, Any]:
    """The paper's identity table on the run's stored scores (never re-scored), with GT lesion ids of
    tracks from box overlap."""
    pairs = pairs_from_json(identity_doc["pairs"])
    # The grid re-proposes under the run's own rules (node veto, size veto, ambiguity margin...), not
    # today's defaults, so it grades what the run would have proposed at each threshold.
    run_params = IdentityParams.from_dict(identity_doc.get("params", {}))
    reject, adopted = run_params.reject_threshold, run_params.merge_threshold
    track_ids = sorted({int(t) for les in identity_doc.get("lesions", []) for t in les["tracks"]}
                       | {t for p in pairs for t in (p.a, p.b)})
    ev = evaluate_identity(pairs, lesion_of_track, reject=reject, thresholds=params.identity_thresholds,
                           sweep_step=params.identity_sweep_step, track_ids=track_ids,
                           params=run_params).to_dict()
    dist = ev["distributions"]
    medians = {c: {g: _r(dist[c][g]["median"]) for g in ("same", "different")} for c in dist}
    cannot = sum(p.cannot_link_frame is not None for p in pairs)
    by_gt = Counter(lesion_of_track.get(t) for t in track_ids)
    return {
        "pairs": ev["pairs"], "same_pairs": ev["same_pairs"], "different_pairs": ev["different_pairs"],
        "cannot_links": cannot, "reject_threshold": reject, "adopted_threshold": adopted,
        "tracks": len(track_ids), "tracks_without_gt_lesion": by_gt.get(None, 0),
        "run_lesions": len(identity_doc.get("lesions", [])),
        "table": ev["table"], "sweep": ev["sweep"], "best_pure": ev["best_pure"],
        "best_pure_accepted": ev["best_pure_accepted"], "medians": medians, "distributions": dist,
        "gt_lesion_of_track": {str(k): v for k, v in sorted(lesion_of_track.items())},
    }


# ---- Layer 3 ------------------------------------------------------------------------------------------

def depth_section(depth_report: dict[str, Any] | None, videos: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per-video medians and overall (mean of medians) per method from `evaluate_folders`' report."""
    if depth_report is None:
        return {"skipped": "no depth evaluation in this run"}
    methods = {}
    for m, body in depth_report["methods"].items():
        methods[m] = {"videos": {v: {k: _r(x) for k, x in s.items()} for v, s in body["videos"].items()},
                      "overall": {k: _r(x) for k, x in body["overall"].items()}}
    engine = depth_report.get("engine", {}).get("name")
    o = {m: b["overall"] for m, b in methods.items()}
    beats = None
    if engine in o and len(o) > 1:
        beats = {b: {"absrel": _finite_lt(o[engine]["absrel"], o[b]["absrel"]),
                     "delta125": _finite_lt(o[b]["delta125"], o[engine]["delta125"])}
                 for b in o if b != engine}
    return {"protocol": depth_report["protocol"], "engine": engine, "methods": methods,
            "engine_beats": beats, "videos": videos or {}, "seconds": depth_report.get("seconds")}


def _finite_lt(a: float | None, b: float | None) -> bool | None:
    return None if a is None or b is None else bool(a < b)


# ---- Track quality --------------------------------------------------------------------------------------

def quality_section(tracks_doc: dict[str, Any], local3d_doc: dict[str, Any] | None = None) -> dict[str, Any]:
    """Flag counts over tracks (a track may carry several). The local-3D flag is taken from the track's
    quality when Layer 3 filled it there, else from local3d.json's `feasible`."""
    clouds = {int(c["track_id"]): c for c in (local3d_doc or {}).get("clouds", [])}
    counts: Counter[str] = Counter()
    per_track = []
    clean = 0
    for t in tracks_doc["tracks"]:
        q = t.get("quality") or {}
        flags = set(q.get("flags", []))
        cloud = clouds.get(int(t["id"])) if t.get("id") is not None else None
        if "local3d" not in flags and q.get("local3d") is None and cloud is not None and not cloud.get("feasible"):
            flags.add("local3d")
        counts.update(flags)
        clean += not flags
        per_track.append({"track": t.get("id"), "flags": sorted(flags)})
    return {"tracks": len(tracks_doc["tracks"]), "clean": clean, "flagged": len(tracks_doc["tracks"]) - clean,
            "counts": {f: counts.get(f, 0) for f in (*QUALITY_FLAGS, *sorted(set(counts) - set(QUALITY_FLAGS)))},
            "local3d_clouds": len(clouds), "per_track": per_track}


# ---- Markdown -------------------------------------------------------------------------------------------

def _fmt(x: Any, nd: int = 4) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{nd}f}" if np.isfinite(x) else "–"
    if isinstance(x, int):
        return f"{x:,}"
    return str(x)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def markdown_revisit(sec: dict[str, Any]) -> str:
    rows = [[r["method"], r["localized_fraction"], r["events"], r["distinct_revisit_nodes"], r["max_gap"]]
            for r in sec["rows"]]
    loc = [[s["variant"], s["localized"], s["precision"], s["recall"], s["events"], s["event_precision"],
            s["true_repasses"], s["repass_recall"], f"{s['found_episodes']}/{s['repass_episodes']}"]
           for s in sec["localization"]]
    return "\n\n".join([
        f"### Revisit detection (adopted {sec['adopted_variant']}; {sec['nodes']} nodes, entry cut at video "
        f"frame {sec['entry_cut']['video_frame']})",
        _table(["Method", "Localized", f"Events (>{sec['gap_threshold_registry_frames']})", "Nodes", "Max gap"], rows),
        f"Gaps are in registry frames (stride {sec['stride']}). Variants not stored by Layer 1 were "
        "re-localized from descriptors.npz by evaluate.",
        f"### Localization against GT arc length (tolerance {sec['arc_tolerance_mm']} mm)",
        _table(["Variant", "Localized", "Precision", "Recall", "Events", "Event precision", "True re-passes",
                "Re-pass recall", "Episodes found"], loc),
        "A localization is correct when the query's true arc length lies within the tolerance of the "
        "arc-length span of the node's views; queries no map node covers leave the recall denominator.",
        f"#### {sec['adopted_variant']} at other tolerances",
        _table(["Tolerance (mm)", "Precision", "Recall", "Event precision", "Re-pass recall"],
               [[f"{s['tolerance']:g}", s["precision"], s["recall"], s["event_precision"], s["repass_recall"]]
                for s in sec.get("tolerance_sweep", [])]),
    ])


def markdown_tracking(sec: dict[str, Any]) -> str:
    summary = _table(
        ["Tracks", "Tracked frames", "Mean IoU", "Median IoU", "Outside every GT box", "Mean coverage",
         "Appearances ≥80% covered", "Seeded appearances ≥80%", "Drift frames"],
        [[sec["tracks"], sec["tracked_frames"], sec["mean_iou"], sec["median_iou"], sec["outside_gt_fraction"],
          sec["mean_appearance_coverage"], f"{sec['appearances_covered_80']}/{sec['appearances']}",
          f"{sec['seeded_appearances_covered_80']}/{sec['seeded_appearances']}", sec["drift_frames"]]])
    per = _table(["GT lesion", "Tracks", "Coverage per appearance"],
                 [[les, sec["tracks_per_lesion"].get(les, 0), " / ".join(_fmt(c, 2) for c in cov)]
                  for les, cov in sec["coverage"].items()])
    return "\n\n".join([
        f"### Tracking (stride {sec['stride']})", summary, per,
        "IoU against the GT lesion each track overlaps most (summed box IoU); an appearance is one GT "
        f"observation (box gaps up to {sec['observation_gap_frames']} frames do not split it); coverage = share "
        "of its visible frames (stride grid) with an overlapping track box; seeded = the appearance holding "
        "the track's prompt frame, covered by that track alone; drift = tracked frames "
        f"while that lesion is not visible. {sec['attribution_differs_from_prompt']} track(s) ended up "
        "attributed to another lesion than the one under their prompt box."])


def markdown_identity(sec: dict[str, Any]) -> str:
    def rows(rs: Sequence[dict[str, Any]]) -> list[list[Any]]:
        return [[f"{r['threshold']:.2f}" + (" (adopted)" if abs(r["threshold"] - sec["adopted_threshold"]) < 1e-9
                                             else ""), r["merged"], r["queue"], r["rejected"],
                 r["gt_mixed_clusters"], r["purity"], r["recall"], r["cluster_recall"],
                 "/".join(str(v) for v in r["clusters_per_lesion"].values())] for r in rs]

    head = ["Auto-merge", "Merged", "Queue", "Rejected", "GT-mixed", "Purity", "Same-GT recall",
            "Cluster recall", "Clusters per GT lesion"]
    bp = sec["best_pure"]
    med = sec["medians"]
    return "\n\n".join([
        f"### Lesion identity ({sec['pairs']} candidate pairs: {sec['same_pairs']} same-lesion, "
        f"{sec['different_pairs']} different; reject fixed at {sec['reject_threshold']})",
        _table(head, rows(sec["table"])),
        "Best same-lesion recall at purity 1.0 over the sweep: " + (
            "none (no pure merge)" if bp is None else f"threshold {bp['threshold']:.2f}, recall {bp['recall']:.4f}, "
            f"{bp['merged']} merged"),
        "Score medians (same / different lesion): " + "; ".join(
            f"{c} {_fmt(v['same'])} / {_fmt(v['different'])}" for c, v in med.items()),
        "#### Fine sweep", _table(head, rows(sec["sweep"])),
        "GT lesion of a track = the GT lesion its boxes overlap most (summed IoU); tracks overlapping none "
        f"count as no lesion ({sec['tracks_without_gt_lesion']} such tracks). Purity = same-lesion share of "
        "merged pairs (– when nothing merged); recall = merged same-lesion pairs / same-lesion pairs.",
    ])


def markdown_depth(sec: dict[str, Any]) -> str:
    if "skipped" in sec:
        return f"### Local 3D depth\n\nskipped: {sec['skipped']}"
    rows = []
    for m, body in sec["methods"].items():
        for v, s in body["videos"].items():
            rows.append([m, v, s["absrel"], _fmt(s["rmse_mm"], 2), s["delta125"], s["frames"]])
        o = body["overall"]
        rows.append([m, "overall (mean of medians)", o["absrel"], _fmt(o["rmse_mm"], 2), o["delta125"],
                     f"{o['videos']} videos"])
    p = sec["protocol"]
    return "\n\n".join([
        f"### Local 3D depth ({sec['engine']} vs baselines)",
        _table(["Engine", "Video", "AbsRel", "RMSE (mm)", "δ<1.25", "Frames"], rows),
        f"{p['frames_per_video']} linearly spaced frames per video, per-frame median scale alignment over valid "
        "GT pixels (0–100 mm); a video's figure is the median over its frames. Baselines from the same run: "
        "`constant` (one depth everywhere) and `photometric_only`.",
    ])


def markdown_quality(sec: dict[str, Any]) -> str:
    return "\n\n".join([
        "### Track quality flags",
        _table(["Tracks", "Clean", "Flagged", *sec["counts"].keys()],
               [[sec["tracks"], sec["clean"], sec["flagged"], *sec["counts"].values()]]),
        "A track may carry several flags (rule-based proxy; constants in each track's quality.params).",
    ])


MARKDOWN = {"revisit": markdown_revisit, "tracking": markdown_tracking, "identity": markdown_identity,
            "depth": markdown_depth, "quality": markdown_quality}


def markdown(report: dict[str, Any]) -> str:
    parts = [f"# Evaluation of {report['run_dir']}", "",
             f"Ground truth: {report['gt_dir']}. Parameters: `{json.dumps(report['params'])}`.", ""]
    for name, fn in MARKDOWN.items():
        sec = report["sections"].get(name)
        if sec is None:
            continue
        parts += [fn(sec) if "skipped" not in sec or name == "depth" else f"### {name}\n\nskipped: {sec['skipped']}",
                  ""]
    return "\n".join(parts)
