"""Linking two examinations of one colon: place, lesion identity and cost, on app.synth pairs.

    python benchmarks/bench_cross_exam.py --pairs 19:119 29:129 41:141 53:153 61:161 [--frames 1500]
    python benchmarks/bench_cross_exam.py --long [--frames 9000 --repeat 5]    # cost at 45,000 frames

Each pair A:B renders procedure A (`lesionmap synth --seed A`, realistic speed) and a second
examination of its colon (`lesionmap synth --same-colon-as A --seed B`: a new path and speed, light,
preparation and scope roll; lesions grown, removed or new), cached under --cache. Per procedure
Layer 1 runs as `lesionmap analyze` runs it (default settings). Tracks are GT-derived, one per
observation a physician could prompt, with views cut from the decoded video
(app/evaluation/identity_synth.py, as Layer 4's own benchmark), and each procedure's lesions are its
within-procedure identity with no physician decision. The link is app/pipeline/cross_exam.py.

Reported per pair and pooled:
- place: precision / recall at --tolerance mm (20) of B's withdrawal and re-pass frames against A's
  entry map (app/evaluation/cross_exam.py);
- identity: purity and recall of the auto-merged cross pairs, review-queue size, same-lesion pairs
  merged or queued, same-lesion pairs rejected;
- cost: the link's seconds (localization + identity) against a decode-only pass over B at Layer 1's
  stride and working width, in the same run.
--long: the localization's cost when B has 45,000 frames (Layer 1's fixture video, remuxed
--repeat times as bench_topology.py does) against A = the same video unrepeated, beside B's
decode-only pass in the same run. The machine may be shared: compare ratios, not seconds."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.engines.descriptor.shared import shared_columns  # noqa: E402
from app.pipeline import video  # noqa: E402
from app.pipeline.topology import TopologyParams, run_topology  # noqa: E402
from app.pipeline.topology.result import load_descriptors  # noqa: E402


def render(cache: Path, seed_a: int, seed_b: int, frames: int, size: str, lesions: int) -> tuple[Path, Path]:
    a, b = cache / f"a{seed_a}_{frames}_{size}", cache / f"b{seed_a}_{seed_b}_{frames}_{size}"
    cli = [sys.executable, "-m", "app.cli", "synth"]
    if not (a / "manifest.json").exists():
        subprocess.run([*cli, str(a), "--frames", str(frames), "--size", size, "--lesions", str(lesions),
                        "--seed", str(seed_a), "--workers", "2"], check=True, cwd=ROOT)
    if not (b / "manifest.json").exists():
        subprocess.run([*cli, str(b), "--same-colon-as", str(a), "--seed", str(seed_b), "--workers", "2"],
                       check=True, cwd=ROOT)
    return a, b


def topology(proc: Path) -> tuple[dict[str, Any], np.ndarray]:
    out = proc / "layer1"
    if not (out / "topology.json").exists():
        run_topology(proc / "video.mp4", TopologyParams()).save(out)
    return json.loads((out / "topology.json").read_text()), load_descriptors(out / "descriptors.npz")


def decode_only(path: Path, stride: int, width: int) -> float:
    t = time.perf_counter()
    for _ in video.iter_frames(path, stride=stride, width=width):
        pass
    return time.perf_counter() - t


def procedure_lesions(truth: Any, doc: dict[str, Any], embedder: Any, params: Any, verifier: Any):
    """GT-derived tracks with views, and the within-procedure lesions Layer 4 makes of them."""
    from app.evaluation.identity_synth import gt_observation_tracks
    from app.pipeline.assemble import registry_nodes
    from app.pipeline.identity import apply_decisions, nodes_for_frames, score_tracks
    from app.synth.followup import world_of

    tracks, gt = gt_observation_tracks(truth, world_of(truth))
    nodes = registry_nodes(doc)
    for t in tracks:
        t.nodes = nodes_for_frames(t.frames, nodes, int(doc["stride"]))
    pairs = score_tracks(tracks, embedder, params, verifier, stride=int(doc["stride"]))
    clustering, _ = apply_decisions([t.track_id for t in tracks], pairs, params)
    return tracks, {les.lesion_id: list(les.tracks) for les in clustering.lesions}, gt


def one_pair(a_dir: Path, b_dir: Path, tolerance: float) -> dict[str, Any]:
    from app.core.config import Settings
    from app.engines.base import verifier_of
    from app.engines.load import load_engine
    from app.evaluation.cross_exam import identity_scores, majority, place_scores
    from app.pipeline.cross_exam import link
    from app.pipeline.identity import IdentityParams
    from app.synth.truth import load_truth

    truth_a, truth_b = load_truth(a_dir), load_truth(b_dir)
    doc_a, desc_a = topology(a_dir)
    doc_b, desc_b = topology(b_dir)
    settings = Settings()
    embedder = load_engine("embedder", settings)
    verifier = verifier_of(embedder)
    params = IdentityParams.from_settings(settings)
    tracks_a, lesions_a, gt_a = procedure_lesions(truth_a, doc_a, embedder, params, verifier)
    tracks_b, lesions_b, gt_b = procedure_lesions(truth_b, doc_b, embedder, params, verifier)
    decode_s = decode_only(truth_b.video_path, int(doc_b["stride"]), int(doc_b["params"]["work_width"]))
    columns = shared_columns(doc_a["descriptor"], desc_a.shape[1])
    t = time.perf_counter()
    result = link(doc_a, desc_a, doc_b, desc_b, columns, tracks_a, lesions_a, tracks_b, lesions_b, embedder, params,
                  verifier)
    link_s = time.perf_counter() - t
    place = place_scores(result.localization.frame_node, result.stride_b, doc_a, result.localization.map_nodes,
                         truth_a.arc_length,
                         truth_b.arc_length, truth_b.phase != "insertion", tolerance)
    uid_a = {lid: majority([gt_a[t] for t in tids]) for lid, tids in lesions_a.items()}
    uid_b = {lid: majority([gt_b[t] for t in tids]) for lid, tids in lesions_b.items()}
    ident = identity_scores([p.to_dict() for p in result.pairs], uid_a, uid_b)
    # lesions in both examinations that each procedure's GT tracks saw at all
    both = sorted(set(uid_a.values()) & set(uid_b.values()) - {None})
    return {"a": str(a_dir), "b": str(b_dir), "frames_a": truth_a.frame_count, "frames_b": truth_b.frame_count,
            "nodes_a": len(doc_a["nodes"]), "nodes_b": len(doc_b["nodes"]),
            "place": place, "identity": ident, "gt_lesions_tracked_in_both": both,
            "matches_confident": sum(1 for m in result.localization.matches if m.a_node is not None),
            "calibration": result.localization.calibration,
            "link_s": round(link_s, 2), "link_timings_s": result.timings_s, "decode_only_b_s": round(decode_s, 2),
            "link_vs_decode": round(link_s / decode_s, 3)}


def pooled(rows: list[dict[str, Any]]) -> dict[str, Any]:
    p = {k: sum(r["place"][k] for r in rows) for k in ("localized", "correct", "covered")}
    rec_correct = sum(r["place"]["recall"] * r["place"]["covered"] for r in rows)
    i = {k: sum(r["identity"][k] for r in rows) for k in ("auto_merged", "auto_merged_same", "same_pairs", "queue",
                                                          "queued_same", "same_rejected")}
    return {"place_precision": p["correct"] / max(p["localized"], 1), "place_recall": rec_correct / max(p["covered"], 1),
            "identity_purity": i["auto_merged_same"] / i["auto_merged"] if i["auto_merged"] else float("nan"),
            "identity_recall": i["auto_merged_same"] / max(i["same_pairs"], 1),
            "merged_or_queued": (i["auto_merged_same"] + i["queued_same"]) / max(i["same_pairs"], 1),
            "same_rejected": i["same_rejected"], "queue_total": i["queue"], **i,
            "link_vs_decode_mean": float(np.mean([r["link_vs_decode"] for r in rows]))}


def long_cost(args: argparse.Namespace) -> dict[str, Any]:
    """Localization of a 45,000-frame B against A, beside B's decode-only pass."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_topology import ensure_video, repeat_video

    from app.pipeline.cross_exam import localize_procedures

    base, _ = ensure_video(args.cache, args.frames)
    long = repeat_video(base, args.repeat) if args.repeat > 1 else base
    docs = {}
    for name, path in (("a", base), ("b", long)):
        out = args.cache / f"layer1_{path.stem}"
        if not (out / "topology.json").exists():
            run_topology(path, TopologyParams()).save(out)
        docs[name] = (json.loads((out / "topology.json").read_text()), load_descriptors(out / "descriptors.npz"))
    (doc_a, desc_a), (doc_b, desc_b) = docs["a"], docs["b"]
    decode_s = decode_only(long, int(doc_b["stride"]), int(doc_b["params"]["work_width"]))
    t = time.perf_counter()
    loc = localize_procedures(doc_a, desc_a, doc_b, desc_b, shared_columns(doc_a["descriptor"], desc_a.shape[1]))
    link_s = time.perf_counter() - t
    return {"frames_b": video.probe(long).frame_count, "registry_b": int(desc_b.shape[0]), "nodes_a": len(doc_a["nodes"]),
            "decode_only_b_s": round(decode_s, 2), "localization_s": round(link_s, 2),
            "localization_vs_decode": round(link_s / decode_s, 3),
            "localized_fraction": float(np.mean(loc.frame_node >= 0))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", nargs="*", default=["19:119", "29:129", "41:141", "53:153", "61:161"],
                    help="SEED_A:SEED_B per pair (held out: none of these seeds was tuned on)")
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--size", default="320x280")
    ap.add_argument("--lesions", type=int, default=4)
    ap.add_argument("--tolerance", type=float, default=20.0, help="mm of arc length")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/lesionmap-cross"))
    ap.add_argument("--long", action="store_true", help="only the 45,000-frame cost (--frames x --repeat)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    if args.long:
        if args.frames == 1500:
            args.frames = 9000
        out: dict[str, Any] = {"long": long_cost(args)}
        print(json.dumps(out, indent=1))
    else:
        rows = []
        for spec in args.pairs:
            sa, sb = (int(v) for v in spec.split(":"))
            a, b = render(args.cache, sa, sb, args.frames, args.size, args.lesions)
            row = one_pair(a, b, args.tolerance)
            rows.append(row)
            pl, idn = row["place"], row["identity"]
            print(f"{spec}: place P {pl['precision']:.3f} R {pl['recall']:.3f} ({pl['localized']}/{pl['queries']} "
                  f"localized) | identity merged {idn['auto_merged']} (same {idn['auto_merged_same']}) of "
                  f"{idn['same_pairs']} same pairs, queue {idn['queue']} (same {idn['queued_same']}), same rejected "
                  f"{idn['same_rejected']} | link {row['link_s']} s = {row['link_vs_decode']} x decode-only "
                  f"({row['decode_only_b_s']} s)", flush=True)
        out = {"pairs": rows, "pooled": pooled(rows), "tolerance_mm": args.tolerance}
        print(json.dumps(out["pooled"], indent=1))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
