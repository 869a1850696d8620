"""One evaluation run: a run's layer documents (a run directory, or the database through its store)
scored against a synthetic procedure's ground truth; writes evaluation.json and evaluation.md
(everything), tables/<name>.json|.md (revisit, tracking, identity, depth, quality), figures/<name>.png
and depth/ (the depth protocol's predictions and metrics). See docs/evaluation.md.

Ground truth is read here and handed as arrays to the scoring functions; nothing written here is read
back by the pipeline."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.stores.base import RunStore


def _params(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from app.evaluation.report import EvaluationParams

    p = EvaluationParams()
    over = {"arc_tolerance_mm": args.arc_tolerance_mm, "depth_on": args.depth,
            "depth_frames": args.depth_frames, "depth_max_tracks": args.depth_tracks}
    return replace(p, **{k: v for k, v in over.items() if v is not None})


def depth_videos(tracks_doc: dict[str, Any] | None, gt_dir: Path, out: Path, params: Any) -> tuple[list[Path], dict]:
    """C3VD-style folders of GT frames to score: each of the longest tracks' visible interval [first,
    last] (what Layer 3 reconstructs), or the whole procedure as one video."""
    from app.evaluation.depth_c3vd import export_synth

    if params.depth_on == "procedure" or not tracks_doc:
        return [gt_dir], {gt_dir.name: {"source": "procedure"}}
    usable = [t for t in tracks_doc["tracks"] if t.get("first") is not None and t.get("last") is not None
              and t["last"] > t["first"]]
    usable.sort(key=lambda t: (-(t["last"] - t["first"]), t["id"]))
    folders, meta = [], {}
    for t in usable[:params.depth_max_tracks]:
        name = f"track_{t['id']}"
        folders.append(export_synth(gt_dir, out / "gt" / name, params.depth_frames, t["first"], t["last"]))
        meta[name] = {"source": "track", "track_id": t["id"], "first": t["first"], "last": t["last"]}
    if not folders:
        return [gt_dir], {gt_dir.name: {"source": "procedure (no track with two visible frames)"}}
    return folders, meta


def _depth_engine_name(args: argparse.Namespace, config: dict[str, Any] | None) -> str | None:
    if args.engine:
        return args.engine
    return ((config or {}).get("settings") or {}).get("depth_engine")


def _check_same_video(run: str, ingest: dict[str, Any] | None, truth: Any) -> None:
    """The run must have analysed GTDIR's video: compare the sha256 its ingest recorded."""
    import hashlib

    want = (ingest or {}).get("video_sha256")
    if want is None or not truth.video_path.is_file():
        return
    digest = hashlib.sha256()
    with truth.video_path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    if digest.hexdigest() != want:
        raise ValueError(f"{run} was made from another video than {truth.video_path} (sha256 differs): wrong --gt?")


def evaluate_run(args: argparse.Namespace, log=print, store: RunStore | None = None) -> dict[str, Any]:
    """Evaluate a run directory (`args.run_dir`), or the run a store holds (the demo's procedure)."""
    from app.evaluation import report as rp
    from app.evaluation.figures import write_figures
    from app.stores.run_dir import RunDirStore
    from app.synth import load_truth

    run_dir: Path | None = args.run_dir
    if store is None:
        if not run_dir.is_dir():
            raise FileNotFoundError(f"{run_dir} is not a run directory")
        store = RunDirStore(run_dir)
    out: Path = args.out or run_dir / "evaluation"
    params = _params(args)
    truth = load_truth(args.gt)
    gt = rp.GroundTruth.from_truth(truth)
    docs = store.documents()
    _check_same_video(str(run_dir or "the procedure"), docs["ingest"], truth)
    if docs["topology"] is None and docs["tracks"] is None:
        raise FileNotFoundError(f"{run_dir} holds neither topology.json nor tracks.json")
    topo = docs["topology"]
    t0 = time.perf_counter()
    sections: dict[str, Any] = {}
    timings: dict[str, float] = {}

    def timed(name: str, fn, *a):
        t = time.perf_counter()
        sections[name] = fn(*a)
        timings[name] = round(time.perf_counter() - t, 2)

    if topo is not None:
        desc_path = store.descriptors_path()
        descriptors = None
        if desc_path.is_file():
            from app.pipeline.topology import load_descriptors

            descriptors = load_descriptors(desc_path)
        timed("revisit", rp.revisit_section, topo, gt, params, descriptors)
    else:
        sections["revisit"] = {"skipped": "no topology.json"}
    tracks = docs["tracks"]
    if tracks is not None:
        timed("tracking", rp.tracking_section, tracks, gt)
        timed("quality", rp.quality_section, tracks, docs["local3d"])
    else:
        sections["tracking"] = sections["quality"] = {"skipped": "no tracks.json"}
    if docs["identity"] is not None and tracks is not None:
        timed("identity", rp.identity_section, docs["identity"], rp.track_lesions(sections["tracking"]), params)
    else:
        sections["identity"] = {"skipped": "no identity.json" if tracks is not None else "no tracks.json"}
    if params.depth_on != "none":
        from app.evaluation.depth_folders import depth_engine, evaluate_folders

        t = time.perf_counter()
        depth_dir = out / "depth"
        folders, meta = depth_videos(tracks, Path(args.gt), depth_dir, params)
        engine = depth_engine(_depth_engine_name(args, docs["config"]))
        rep = evaluate_folders(folders, depth_dir, engine, params.depth_frames, log=lambda m: None)
        sections["depth"] = rp.depth_section(rep, meta)
        timings["depth"] = round(time.perf_counter() - t, 2)
    else:
        sections["depth"] = {"skipped": "--depth none"}

    report = {"schema": "lesionmap.evaluation/1", "run_dir": str(run_dir or "the procedure"), "gt_dir": str(args.gt),
              "params": params.to_dict(), "config_hash": (docs["config"] or {}).get("hash"),
              "gt": {"frames": gt.frame_count, "lesions": gt.lesion_ids, "insertion_end": gt.insertion_end},
              "sections": sections}
    tables = out / "tables"
    tables.mkdir(parents=True, exist_ok=True)
    for name, sec in sections.items():
        (tables / f"{name}.json").write_text(json.dumps(rp.json_ready(sec), indent=1))
        md = rp.MARKDOWN[name](sec) if "skipped" not in sec or name == "depth" else f"skipped: {sec['skipped']}"
        (tables / f"{name}.md").write_text(md + "\n")
    t = time.perf_counter()
    figures = write_figures({"topology_doc": topo, **sections}, out / "figures")
    timings["figures"] = round(time.perf_counter() - t, 2)
    timings["total"] = round(time.perf_counter() - t0, 2)
    report["figures"] = {k: str(Path(v).relative_to(out)) for k, v in figures.items()}
    report["timings_s"] = timings
    (out / "evaluation.json").write_text(json.dumps(rp.json_ready(report), indent=1))
    (out / "evaluation.md").write_text(rp.markdown(report))
    return report
