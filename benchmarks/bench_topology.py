"""Layer 1 throughput and memory against a decode-only pass over the same video, in the same run.

    python benchmarks/bench_topology.py --frames 45000            # makes (and caches) a 1240x1080 video
    python benchmarks/bench_topology.py --frames 9000 --repeat 5   # 45,000 frames by remuxing 9000 x 5
    python benchmarks/bench_topology.py --video some.mp4 [--arc arc.npy]
    python benchmarks/bench_topology.py --synth DIR [DIR ...]     # accuracy on app.synth procedures
    python benchmarks/bench_topology.py --places DIR [DIR ...] [--scale 128x112]   # folders with places.json

--synth runs the layer as `lesionmap analyze` does (default settings, stride auto) on each procedure that
`lesionmap synth` wrote and scores the adopted variant (entry_tp050) on the withdrawal and re-pass
frames against the ground-truth place, at --synth-tolerance mm of arc length and at 10 mm (the realistic-speed table of benchmarks/RESULTS.md).

--places scores each folder holding video.mp4 + places.json (true place z_mm per frame, the independent
renderer's format) as shared/reference/independent-l1/README.md defines it: every variant, at 10 and
20 mm, withdrawal frames only (app/evaluation/places.py). --scale WxH adds the same folders rescaled to
WxH (a copy written once under --cache), so one run gives both resolutions.

The test video is the Layer 1 test fixture (a textured strip scanned forward then back through an
octagonal field of view), drawn at 310x270 and upscaled to 1240x1080 so that a 45,000-frame
procedure can be made in minutes; app.synth renders far slower than that at this size. It decodes
somewhat faster than real footage (smooth content, ~20 kB/frame), which makes the ratio stricter.

Decode-only = app.pipeline.video.iter_frames at the same stride and working width (the decode the layer
itself does; H.264 decodes every frame either way). Peak memory = ru_maxrss of this process after the
layer ran (the decode-only pass alone stays far below it)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.pipeline import video  # noqa: E402
from app.pipeline.registry import choose_stride  # noqa: E402
from app.pipeline.topology import TopologyParams, run_topology  # noqa: E402


def machine() -> str:
    import av
    import cv2

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}; {os.cpu_count()} cores; python {platform.python_version()}, numpy {np.__version__}, "
            f"opencv {cv2.__version__}, av {av.__version__}")


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def ensure_video(out_dir: Path, frames: int) -> tuple[Path, Path]:
    from tests.pipeline.topology.strip_video import make_strip_video

    out_dir.mkdir(parents=True, exist_ok=True)
    path, arc = out_dir / f"strip{frames}.mp4", out_dir / f"strip{frames}_arc.npy"
    if not path.exists() or not arc.exists():
        t = time.perf_counter()
        truth = make_strip_video(out_dir, frames=frames, size=(1240, 1080), render_size=(310, 270),
                                 travel=frames * 22000.0 / 45000.0, name=path.name)
        np.save(arc, truth.arc_length)
        print(f"made {path} in {time.perf_counter() - t:.0f} s", flush=True)
    return path, arc


def repeat_video(path: Path, times: int) -> Path:
    """The same H.264 stream remuxed `times` times back to back (packet copy, shifted timestamps): a
    long procedure in seconds where rendering one would take an hour on 2 cores."""
    import av

    out_path = path.with_name(f"{path.stem}_x{times}.mp4")
    if out_path.exists():
        return out_path
    src = av.open(str(path))
    stream = src.streams.video[0]
    packets = [p for p in src.demux(stream) if p.size > 0]
    span = len(packets) * int(round(1 / float(stream.time_base * stream.average_rate)))
    dst = av.open(str(out_path), "w")
    copy = dst.add_stream_from_template(stream)
    for rep in range(times):
        for p in packets:
            p.pts += span if rep else 0
            if p.dts is not None:
                p.dts += span if rep else 0
            p.stream = copy
            dst.mux(p)
    src.close()
    dst.close()
    return out_path


def synth_accuracy(dirs: list[Path], tolerance: float, json_path: Path | None) -> int:
    from app.evaluation.topology import evaluate_variant
    from app.pipeline.topology import ADOPTED, mapping_revisits
    from app.synth.truth import load_truth

    cols = ("procedure", "look", "speed", "frames", "precision", "recall", "precision_10mm", "recall_10mm",
            "localized_returning", "localized_all", "nodes", "rejected", "seq_step", "max_skipped", "revisit_gap",
            "events", "mapping_revisits", "layer_s")
    print(" | ".join(cols))
    rows = []
    for d in dirs:
        truth = load_truth(d)
        t = time.perf_counter()
        result = run_topology(truth.video_path, TopologyParams())
        layer_s = time.perf_counter() - t
        doc = result.to_json()
        s = evaluate_variant(doc, ADOPTED, truth.arc_length, tolerance, truth.phase != "insertion")
        s10 = evaluate_variant(doc, ADOPTED, truth.arc_length, 10.0, truth.phase != "insertion")
        cfg = truth.manifest.get("config", {})
        row = {"procedure": str(d), "look": cfg.get("look", "default"), "speed": cfg.get("speed", "fast"),
               "frames": int(truth.arc_length.size),
               "precision": round(s.returning_precision, 3), "recall": round(s.returning_recall, 3),
               "precision_10mm": round(s10.returning_precision, 3), "recall_10mm": round(s10.returning_recall, 3),
               "revisit_gap": doc["params"]["revisit_gap"],
               "events": doc["variants"][ADOPTED]["summary"]["events"],
               "localized_returning": round(s.returning_localized / max(s.returning_queries, 1), 3),
               "localized_all": doc["variants"][ADOPTED]["summary"]["localized_fraction"],
               "nodes": len(doc["nodes"]), "rejected": len(doc["rejected"]),
               "seq_step": result.params.localization.seq_step, "max_skipped": result.params.mapping.max_skipped,
               "mapping_revisits": mapping_revisits(result.node_map), "layer_s": round(layer_s, 1),
               "returning_covered": s.returning_covered, "returning_queries": s.returning_queries,
               "calibration": doc["calibration"]}
        rows.append(row)
        print(" | ".join(str(row[c]) for c in cols), flush=True)
    if json_path:
        json_path.write_text(json.dumps({"tolerance_mm": tolerance, "procedures": rows}, indent=1))
    return 0


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 128x112, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"{text}: at least 16x16")
    return w, h


def places_accuracy(dirs: list[Path], scales: list[tuple[int, int]], cache: Path, json_path: Path | None) -> int:
    from app.evaluation.places import format_place_table, load_places, rescaled_copy, score_places

    cases = [(d, "source") for d in dirs]
    for size in scales:
        cases += [(rescaled_copy(d, size, cache), f"{size[0]}x{size[1]}") for d in dirs]
    out = []
    for d, scale in cases:
        places = load_places(d)
        t = time.perf_counter()
        result = run_topology(d / "video.mp4", TopologyParams())
        layer_s = time.perf_counter() - t
        doc = result.to_json()
        rows = score_places(doc, places, (10.0, 20.0))
        cal = doc["calibration"]
        print(f"== {d} ({scale}): {len(doc['nodes'])} nodes, {len(doc['rejected'])} rejects, "
              f"seq_step {cal.get('seq_step')}, max_skipped {cal.get('max_skipped')}, "
              f"min_inliers {cal.get('min_inliers')}, revisit_gap {doc['params']['revisit_gap']}, {layer_s:.1f} s")
        print(format_place_table(rows), flush=True)
        out.append({"procedure": str(d), "scale": scale, "nodes": len(doc["nodes"]),
                    "rejected": len(doc["rejected"]), "layer_s": round(layer_s, 1),
                    "revisit_gap": doc["params"]["revisit_gap"], "calibration": cal,
                    "variant_table": doc["variant_table"], "scores": [r.to_json() for r in rows]})
    if json_path:
        json_path.write_text(json.dumps({"cases": out}, indent=1))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--video", type=Path)
    ap.add_argument("--arc", type=Path, help="GT arc length per video frame (.npy) for the evaluation table")
    ap.add_argument("--frames", type=int, default=45000)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/lesionmap-bench"))
    ap.add_argument("--work-width", type=int, default=320)
    ap.add_argument("--tolerance", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=1,
                    help="remux the (cached) video this many times back to back, e.g. 9000 frames x 5")
    ap.add_argument("--json", type=Path, help="write the numbers here too")
    ap.add_argument("--synth", type=Path, nargs="+", help="app.synth procedure directories: accuracy, not speed")
    ap.add_argument("--synth-tolerance", type=float, default=20.0, help="mm of arc length (with --synth)")
    ap.add_argument("--places", type=Path, nargs="+", help="folders with video.mp4 + places.json: accuracy")
    ap.add_argument("--scale", type=parse_size, action="append", default=[],
                    help="with --places: also score the folders rescaled to WxH (repeatable)")
    args = ap.parse_args()
    if args.places:
        return places_accuracy(args.places, args.scale, args.cache, args.json)
    if args.synth:
        return synth_accuracy(args.synth, args.synth_tolerance, args.json)

    if args.video is None:
        args.video, args.arc = ensure_video(args.cache, args.frames)
    if args.repeat > 1:
        args.video = repeat_video(args.video, args.repeat)
        if args.arc is not None:
            tiled = args.arc.with_name(f"{args.arc.stem}_x{args.repeat}.npy")
            np.save(tiled, np.tile(np.load(args.arc), args.repeat))
            args.arc = tiled
    info = video.probe(args.video)
    stride = choose_stride(info.frame_count)
    params = TopologyParams(work_width=args.work_width)

    t = time.perf_counter()
    n = sum(1 for _ in video.iter_frames(args.video, stride=stride, width=args.work_width))
    decode_s = time.perf_counter() - t
    decode_peak = peak_mb()

    t = time.perf_counter()
    result = run_topology(args.video, params)
    layer_s = time.perf_counter() - t
    layer_peak = peak_mb()

    doc = result.to_json()
    decode_fps = info.frame_count / decode_s
    layer_fps = info.frame_count / layer_s
    rows = {
        "video": str(args.video), "source": f"{info.width}x{info.height}", "video_frames": info.frame_count,
        "stride": stride, "registry_frames": n, "work_width": args.work_width,
        "decode_only_s": round(decode_s, 1), "decode_only_fps": round(decode_fps, 1),
        "layer_s": round(layer_s, 1), "layer_fps": round(layer_fps, 1),
        "layer_vs_decode": round(layer_fps / decode_fps, 3),
        "peak_rss_mb_after_decode_only": round(decode_peak, 0), "peak_rss_mb_after_layer": round(layer_peak, 0),
        "stages_s": doc["timings_s"], "nodes": len(doc["nodes"]), "rejected": len(doc["rejected"]),
        "mapping_revisits": doc["mapping"]["revisits"], "calibration": doc["calibration"],
        "variant_table": doc["variant_table"],
    }
    print(f"machine: {machine()}")
    print(f"{'what':34s} {'value':>12s}")
    for k in ("source", "video_frames", "stride", "registry_frames", "decode_only_s", "decode_only_fps",
              "layer_s", "layer_fps", "layer_vs_decode", "peak_rss_mb_after_decode_only",
              "peak_rss_mb_after_layer", "nodes", "rejected", "mapping_revisits"):
        print(f"{k:34s} {rows[k]!s:>12s}")
    print("stages (s):", json.dumps(doc["timings_s"]))
    print("calibration:", json.dumps(doc["calibration"]))
    for r in doc["variant_table"]:
        print("variant", json.dumps(r))
    if args.arc is not None and Path(args.arc).exists():
        from app.evaluation.topology import evaluate_topology, format_table

        rep = evaluate_topology(doc, np.load(args.arc), args.tolerance)
        rows["evaluation"] = rep
        print(f"evaluation (tolerance {args.tolerance} strip px):")
        print(format_table(rep))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
