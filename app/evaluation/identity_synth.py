"""Layer 4 on a synthetic procedure with GT-DERIVED tracks (so identity numbers need not wait for Layer 2).

Tracks: one per GT observation of a lesion (a run of frames in which its box exists, gaps <= the
generator's observation_gap_frames not splitting it); `outside` = the frames of that run without a box;
`boxes` = the GT box per frame (what Layer 2 hands over; NaN where outside).
Views: largest-box, first and last frame of the run, then the largest box in each of equal slices of
the run's boxed frames up to `--views` (8), cropped from the DECODED video (H.264, as the
pipeline sees it) with the lesion's rendered pixel mask. Nodes: Layer 1 (`run_topology`) on the same
video, adopted variant, combined with entry-map mapping membership; `--no-topology` drops the node
component. The GT lesion ids enter only `evaluate_identity`.

    python -m app.evaluation.identity_synth --frames 1500 --lesions 5 --seed 7 --out /tmp/l4eval

`--speed fast` renders at the generator's first camera speed (about 1 mm per withdrawal frame, several
times real video), at which the figures recorded before the realistic speed were measured.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from app.evaluation.identity import evaluate_identity, format_table, plot_identity
from app.pipeline.identity import (
    IdentityParams,
    TrackInput,
    combine_assignments,
    make_view,
    nodes_for_frames,
    score_tracks,
    spread_view_frames,
)


def gt_observation_tracks(truth: Any, world: Any, max_views: int = 8, min_visible: int = 3,
                          min_box_side: float = 16.0) -> tuple[list[TrackInput], dict[int, str]]:
    """One track per GT observation that a physician could have prompted: at least `min_visible` frames
    with a box and a largest box at least `min_box_side` px on its short side (glimpses are dropped)."""
    from app.pipeline.video import read_frames
    from app.synth import render_frame

    index_of = {les.unique_id: les.index for les in world.lesions}
    specs = []
    for les in truth.manifest["lesions"]:
        for ob in les["observations"]:
            specs.append((les["unique_id"], int(ob["first"]), int(ob["last"])))
    specs.sort(key=lambda s: (s[1], s[0]))
    picks: dict[int, list[tuple[int, tuple[float, ...], str]]] = {}
    frames_of: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    gt: dict[int, str] = {}
    tid = 0
    for uid, first, last in specs:
        frames = np.arange(first, last + 1)
        boxes = {f: dict(truth.boxes(int(f))).get(uid) for f in frames}
        outside = np.array([boxes[f] is None for f in frames])
        seen = [f for f in frames if boxes[f] is not None]
        area = {f: (boxes[f][2] - boxes[f][0]) * (boxes[f][3] - boxes[f][1]) for f in seen}
        side = max(min(boxes[f][2] - boxes[f][0], boxes[f][3] - boxes[f][1]) for f in seen)
        if len(seen) < min_visible or side < min_box_side:
            continue
        tid += 1
        views = spread_view_frames(np.asarray(seen), np.array([area[f] for f in seen]), n=max_views)
        uniq = [(f, boxes[f], role) for f, role in views]
        picks[tid] = uniq
        frames_of[tid] = (frames, outside, np.array([boxes[f] if boxes[f] is not None else (np.nan,) * 4
                                                     for f in frames], np.float64))
        gt[tid] = uid
    wanted = sorted({f for v in picks.values() for f, _, _ in v})
    rgb = read_frames(truth.video_path, wanted)
    objmaps = {f: render_frame(world, f).object_map for f in wanted}
    tracks = []
    for tid, views in picks.items():
        uid = gt[tid]
        tv = [make_view(rgb[f], f, box, objmaps[f] == index_of[uid], role) for f, box, role in views]
        frames, outside, track_boxes = frames_of[tid]
        tracks.append(TrackInput(track_id=tid, frames=frames, outside=outside, views=tv, boxes=track_boxes))
    return tracks, gt


def attach_nodes(tracks: list[TrackInput], video_path: Path, cache: Path | None = None) -> dict[str, Any]:
    """Layer 1 nodes per track frame; the per-registry-frame nodes are cached beside the video."""
    t0 = time.perf_counter()
    if cache is not None and cache.exists():
        with np.load(cache) as z:
            registry_nodes, stride = z["nodes"], int(z["stride"])
            n_nodes, n_entry = int(z["n_nodes"]), int(z["n_entry"])
    else:
        from app.pipeline.topology.run import run_topology
        from app.pipeline.topology.variants import ADOPTED, entry_node_ids

        topo = run_topology(video_path)
        entry = entry_node_ids(topo.node_map, topo.cut)
        registry_nodes = combine_assignments(topo.mapping_node_of_frame(), topo.node_of_frame(ADOPTED),
                                             entry_nodes=(max(entry) + 1) if entry else 0)
        stride, n_nodes, n_entry = topo.registry.stride, len(topo.node_map.nodes), len(entry)
        if cache is not None:
            np.savez(cache, nodes=registry_nodes, stride=stride, n_nodes=n_nodes, n_entry=n_entry)
    for t in tracks:
        t.nodes = nodes_for_frames(t.frames, registry_nodes, stride)
    placed = float(np.mean([np.mean(t.nodes[~t.outside] >= 0) for t in tracks])) if tracks else 0.0
    return {"stride": stride, "nodes": n_nodes, "entry_nodes": n_entry,
            "mean_placed_share_of_track_frames": round(placed, 4), "seconds": round(time.perf_counter() - t0, 1)}


def evaluate_synth(out_dir: Path, frames: int, lesions: int, seed: int, width: int,
                   use_topology: bool = True, params: IdentityParams | None = None,
                   clean: bool = False, views: int = 8, speed: str = "realistic") -> dict[str, Any]:
    from app.engines.embedder.classical import ClassicalEmbedder
    from app.synth import SynthConfig, build_world, generate, load_truth

    cfg = SynthConfig(frames=frames, lesions=lesions, seed=seed, width=width, height=width, speed=speed)
    if clean:
        cfg = replace(cfg, blur_share=0.0, fluid_share=0.0, bubbles_share=0.0)
    proc = Path(out_dir) / f"synth_{seed}_{frames}_{lesions}{'_clean' if clean else ''}{'_fast' if speed == 'fast' else ''}"
    truth = load_truth(proc) if (proc / "manifest.json").exists() else None
    if truth is None or SynthConfig.from_dict(truth.manifest["config"]) != cfg:
        # None yet, or one rendered with other settings (an older camera speed): render it, and drop
        # the Layer 1 nodes cached for the old video.
        (proc / "l1_nodes.npz").unlink(missing_ok=True)
        truth = generate(cfg, proc)
    world = build_world(cfg)
    tracks, gt = gt_observation_tracks(truth, world, max_views=views)
    topo = attach_nodes(tracks, truth.video_path, proc / "l1_nodes.npz") if use_topology else None
    stride = topo["stride"] if topo else 1
    params = params or IdentityParams()
    emb = ClassicalEmbedder()
    t0 = time.perf_counter()
    pairs = score_tracks(tracks, emb, params, verifier=emb, stride=stride, fps=truth.fps)
    scoring_s = time.perf_counter() - t0
    ev = evaluate_identity(pairs, gt, reject=params.reject_threshold, track_ids=[t.track_id for t in tracks],
                           params=params)
    observations = sum(len(les["observations"]) for les in truth.manifest["lesions"])
    return {"config": cfg.to_dict(), "tracks": len(tracks), "gt_lesions": len(set(gt.values())),
            "gt_observations": observations,
            "track_rule": "one track per GT observation with >= 3 boxed frames and largest box >= 16 px short side",
            "views_per_track": views,
            "topology": topo, "params": params.to_dict(), "embedder": emb.info(),
            "scoring_seconds": round(scoring_s, 2), "evaluation": ev, "pairs": pairs, "gt": gt}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--lesions", type=int, default=5)
    ap.add_argument("--seed", type=int, action="append")
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--no-topology", action="store_true")
    ap.add_argument("--clean", action="store_true", help="render without blur / fluid / bubbles")
    ap.add_argument("--speed", choices=("realistic", "fast"), default="realistic",
                    help="the generator's camera speed (fast: about 1 mm per withdrawal frame, its first one)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--views", type=int, default=8, help="views per track: representative, first, last, "
                    "then the largest box in equal slices of the visible frames")
    ap.add_argument("--weights", type=float, nargs=3, metavar=("APP", "NODE", "TEMP"))
    args = ap.parse_args(argv)
    params = IdentityParams()
    if args.weights:
        params = replace(params, weight_appearance=args.weights[0], weight_node=args.weights[1],
                         weight_temporal=args.weights[2])
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}")
    all_pairs, all_gt = [], {}
    for seed in args.seed or [7]:
        res = evaluate_synth(args.out, args.frames, args.lesions, seed, args.width, not args.no_topology, params,
                             args.clean, args.views, args.speed)
        ev = res["evaluation"]
        print(f"\nseed {seed}: {res['tracks']} GT-derived tracks (of {res['gt_observations']} GT observations) "
              f"of {res['gt_lesions']} lesions, {ev.pairs} pairs "
              f"({ev.same_pairs} same-lesion); topology {res['topology']}; scoring {res['scoring_seconds']} s")
        print(format_table(ev.table))
        bp = ev.best_pure
        print("best recall at purity 1.0:", None if bp is None else
              f"threshold {bp.threshold:.2f} recall {bp.recall:.4f} merged {bp.merged}")
        med = {k: (v["same"]["median"], v["different"]["median"]) for k, v in ev.distributions.items()}
        print("medians (same, different):", {k: tuple(None if x is None else round(x, 3) for x in v)
                                            for k, v in med.items()})
        doc = {k: v for k, v in res.items() if k not in ("evaluation", "pairs")}
        doc["evaluation"] = ev.to_dict()
        doc["pairs"] = [p.to_dict() for p in res["pairs"]]
        (args.out / f"identity_eval_seed{seed}.json").write_text(json.dumps(doc, default=str))
        plot_identity(ev, args.out / f"identity_seed{seed}.png", params.merge_threshold)
        # Pool across seeds with track ids made unique per seed.
        for p in res["pairs"]:
            all_pairs.append(replace(p, a=p.a + seed * 100000, b=p.b + seed * 100000))
        all_gt.update({t + seed * 100000: f"{seed}:{u}" for t, u in res["gt"].items()})
    if len(args.seed or [7]) > 1:
        pooled = evaluate_identity(all_pairs, all_gt, reject=params.reject_threshold, params=params)
        print(f"\npooled over seeds {args.seed}: {pooled.pairs} pairs ({pooled.same_pairs} same)")
        print(format_table(pooled.table))
        bp = pooled.best_pure
        print("best recall at purity 1.0:", None if bp is None else f"threshold {bp.threshold:.2f} recall {bp.recall:.4f}")
        (args.out / "identity_eval_pooled.json").write_text(json.dumps(pooled.to_dict()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
