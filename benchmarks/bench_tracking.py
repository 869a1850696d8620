"""Layer 2 benchmark: tracking speed of the classical engine, and accuracy on synthetic procedures.

    python benchmarks/bench_tracking.py speed [--frames 150] [--width 1240 --height 1080]
        tracked frames per second (decode + track, one prompt, both directions) against a
        decode-only baseline of the same frames at the same working width.
    python benchmarks/bench_tracking.py accuracy --synth DIR [DIR ...] [--stride 1]
    python benchmarks/bench_tracking.py accuracy --generate 600 --seeds 7 11 [--size 320 280]
        prompts from each procedure's VOC directory (the import path of the pipeline), one seed at the
        first box of every appearance; tracks evaluated against the ground-truth boxes (evaluation
        only). Prints mean IoU over tracked frames, the share of tracked frames outside every GT box,
        and per appearance the share of its visible frames covered by the track seeded on it.
    python benchmarks/bench_tracking.py real [--data ~/.cache/lesionmap/cvc-dev]
        the real development set (built by benchmarks/real_devset.py from a git copy of CVC-ClinicDB
        sequences 1-14), side by side in one run: this tracker, OpenCV TrackerMIL, TrackerCSRT (when
        the contrib build is installed) and a box held still. Prompt = the largest GT region's box on
        each sequence's first frame; per later frame the IoU with the best-matching GT region, 0 after
        a track ended. Prints mean IoU, the share of frames at IoU >= 0.5, and where and why tracks ended.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.engines.tracker.classical import ClassicalParams, ClassicalTracker  # noqa: E402
from app.engines.tracker.proposer import BoxProposer, stock_available  # noqa: E402
from app.evaluation.tracking import (  # noqa: E402
    appearances,
    evaluate_tracks,
    first_appearance,
    seeded_coverage,
)
from app.pipeline.tracking import track_prompt  # noqa: E402
from app.pipeline.tracking.prompts import Prompt, load_voc_dir, seed_prompts  # noqa: E402
from app.pipeline.video import VideoFrames  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import real_devset  # noqa: E402

MIN_APPEARANCE = 10  # shorter appearances (a lesion glimpsed for a few frames) are listed, not scored
MIN_SIDE_WORK_PX = 8  # the 8 px rule: frames with a smaller GT box (at working resolution) are not counted


def machine() -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpus (load {load:.1f}), "
            f"cv2 {cv2.__version__} threads {cv2.getNumThreads()}, python {platform.python_version()}")


# --- speed -----------------------------------------------------------------------------------------


def _speed_video(path: Path, n: int, w: int, h: int) -> tuple:
    """A textured blob gliding over a drifting textured wall at full source resolution."""
    import av

    rng = np.random.default_rng(0)
    wall = cv2.resize(cv2.GaussianBlur(rng.integers(0, 255, (h // 4, w // 4 + n, 3), dtype=np.uint8), (0, 0), 2),
                      (w + 4 * n, h), interpolation=cv2.INTER_LINEAR)
    wall = (0.45 * wall + 0.55 * np.array([170, 80, 70])).astype(np.uint8)
    r = h // 8
    tex = cv2.resize(rng.integers(0, 255, (r // 2, r // 2, 3), dtype=np.uint8), (2 * r + 1, 2 * r + 1))
    tex = (0.35 * tex + 0.65 * np.array([215, 150, 70])).astype(np.uint8)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    ys, xs = np.nonzero(xx ** 2 + yy ** 2 <= r ** 2)
    container = av.open(str(path), "w")
    stream = container.add_stream("libx264", rate=25)
    stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
    stream.options = {"g": "50", "crf": "20", "preset": "veryfast"}
    first_box = None
    for i in range(n):
        img = wall[:, 4 * i:4 * i + w].copy()
        cx, cy = int(w * 0.3 + i * (w * 0.4 / n)), int(h / 2 + h * 0.1 * np.sin(i / 15))
        img[ys + cy - r, xs + cx - r] = tex[ys, xs]
        if i == n // 2:
            first_box = (cx - r, cy - r, cx + r + 1, cy + r + 1)
        for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return first_box


def bench_speed(args: argparse.Namespace) -> None:
    tracker = ClassicalTracker()
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "speed.mp4"
        box = _speed_video(video, args.frames, args.width, args.height)
        prompt = Prompt(frame=args.frames // 2, box=box)
        t0 = time.perf_counter()
        with VideoFrames(video, tracker.work_width) as frames:
            n_dec = sum(1 for _ in frames.frames(0, args.frames))
        t_dec = time.perf_counter() - t0
        t0 = time.perf_counter()
        track = track_prompt(video, prompt, tracker, stride=1, max_frames=args.frames)
        t_trk = time.perf_counter() - t0
    n = len(track.frames)
    print(f"# bench_tracking speed — {machine()}")
    print(f"# source {args.width}x{args.height}, working width {tracker.work_width}, {args.frames} frames, "
          f"one prompt at frame {prompt.frame}, tracked {len(track.tracked)} frames ({track.ended})")
    print(f"{'stage':<28}{'frames':>8}{'seconds':>10}{'frames/s':>10}")
    print(f"{'decode only (baseline)':<28}{n_dec:>8}{t_dec:>10.2f}{n_dec / t_dec:>10.1f}")
    print(f"{'decode + classical track':<28}{n:>8}{t_trk:>10.2f}{n / t_trk:>10.1f}")


# --- accuracy --------------------------------------------------------------------------------------


def _procedures(args: argparse.Namespace, tmp: Path) -> list[Path]:
    if args.synth:
        return [Path(p) for p in args.synth]
    from app.synth import SynthConfig, generate

    out = []
    for seed in args.seeds:
        d = tmp / f"synth{seed}"
        generate(SynthConfig(frames=args.generate, width=args.size[0], height=args.size[1],
                             lesions=args.lesions, seed=seed, workers=args.workers), d)
        out.append(d)
    return out


def first_boxes(prompts: list[Prompt], max_gap: int) -> list[Prompt]:
    """The first box of each appearance (a box following its id's previous box by more than max_gap
    frames starts one): the strictest reading of 'seeded at a lesion's first appearance'."""
    last: dict[str, int] = {}
    out = []
    for p in sorted(prompts, key=lambda p: p.frame):
        key = p.unique_id or p.label
        if key not in last or p.frame - last[key] > max_gap:
            out.append(p)
        last[key] = p.frame
    return out


def _share(covs: list[float]) -> str:
    return f"{sum(c >= 0.8 for c in covs)}/{len(covs)}"


def bench_accuracy(args: argparse.Namespace) -> dict:
    from app.synth import load_truth

    tracker = ClassicalTracker(ClassicalParams(**json.loads(args.params)) if args.params else None)
    rows, all_tracks_report, seeded = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for root in _procedures(args, Path(tmp)):
            truth = load_truth(root)
            gap = int(truth.manifest.get("config", {}).get("observation_gap_frames", 3))
            stride = args.stride
            gt = {i: truth.boxes(i) for i in range(0, truth.frame_count, stride)}
            w, h = truth.size
            # the 8 px rule: a GT box under 8 working pixels on its shorter side is a lesion far down the
            # lumen that no tracker (and no physician) can follow; those frames are left out of the count
            min_side = MIN_SIDE_WORK_PX * w / min(w, tracker.work_width)
            visible = {i: [(lid, b) for lid, b in boxes if min(b[2] - b[0], b[3] - b[1]) >= min_side]
                       for i, boxes in gt.items()}
            voc = [p for p in load_voc_dir(truth.voc_dir, w, h, truth.frame_count) if p.frame % stride == 0]
            prompts = seed_prompts(voc, max_gap=gap * stride, width=w, height=h) if args.seed == "import" else \
                first_boxes(voc, max_gap=gap * stride)
            t0 = time.perf_counter()
            tracks = [track_prompt(truth.video_path, p, tracker, stride=stride) for p in prompts]
            seconds = time.perf_counter() - t0
            report = evaluate_tracks(tracks, gt, stride)
            apps = appearances(gt, stride, max_gap=gap * stride)
            for p, tr in zip(prompts, tracks, strict=True):
                runs = apps.get(p.unique_id, [])
                run = next((r for r in runs if r[0] <= p.frame <= r[-1]), None)
                if run is None:
                    continue
                big = [f for f in run if any(lid == p.unique_id for lid, _ in visible[f])]
                seeded.append({"procedure": root.name, "lesion": p.unique_id, "start": run[0], "frames": len(run),
                               "frames_8px": len(big), "first": run is first_appearance(runs),
                               "first_long": run is first_appearance(runs, MIN_APPEARANCE),
                               "covered": seeded_coverage(tr, gt, p.unique_id, run),
                               "covered_8px": seeded_coverage(tr, gt, p.unique_id, big) if big else None})
            rows.append((root.name, truth.frame_count, len(tracks), report, seconds))
            all_tracks_report.append(report)
    n = sum(r.tracked_frames for r in all_tracks_report)
    mean_iou = sum(r.mean_iou * r.tracked_frames for r in all_tracks_report) / n if n else 0.0
    outside = sum(r.outside_gt_fraction * r.tracked_frames for r in all_tracks_report) / n if n else 0.0
    long_runs = [s["covered"] for s in seeded if s["frames"] >= MIN_APPEARANCE]
    # The strict first-appearance figure takes a lesion's first appearance however short and counts all
    # its frames; the 8 px figure counts only its frames whose GT box is >= 8 working pixels on the
    # shorter side (a prompted tracker cannot follow the few-pixel dots a first appearance starts as).
    # Both are printed, the strict one first.
    firsts = [s["covered"] for s in seeded if s["first"]]
    firsts_8 = [s["covered_8px"] for s in seeded if s["first"] and s["covered_8px"] is not None]
    all_8 = [s["covered_8px"] for s in seeded if s["covered_8px"] is not None]
    print(f"# bench_tracking accuracy — {machine()} — classical tracker, stride {args.stride}, seeds: {args.seed}")
    print(f"{'procedure':<14}{'frames':>7}{'tracks':>7}{'tracked':>8}{'meanIoU':>8}{'outside':>8}"
          f"{'drift':>6}{'cov>=.8':>9}{'8px':>7}{'sec':>7}")
    for name, frames, k, r, sec in rows:
        mine = [s for s in seeded if s["procedure"] == name]
        long_mine = [s["covered"] for s in mine if s["frames"] >= MIN_APPEARANCE]
        eight = [s["covered_8px"] for s in mine if s["covered_8px"] is not None]
        print(f"{name:<14}{frames:>7}{k:>7}{r.tracked_frames:>8}{r.mean_iou:>8.3f}{r.outside_gt_fraction:>8.3f}"
              f"{r.drift_frames:>6}{_share(long_mine):>9}{_share(eight):>7}{sec:>7.1f}")
    print(f"{'all':<14}{'':>7}{'':>7}{n:>8}{mean_iou:>8.3f}{outside:>8.3f}{'':>6}{_share(long_runs):>9}"
          f"{_share(all_8):>7}")
    print("\n# seeded appearances: coverage of the appearance's visible frames by the track seeded on it.")
    print("# An appearance is a maximal run of a lesion's GT-visible frames on the stride grid in which no gap")
    print("# exceeds the generator's observation_gap_frames (3). 'first' marks the lesion's first appearance;")
    print(f"# 'cov' counts all its frames, 'cov8' only those whose GT box is >= {MIN_SIDE_WORK_PX} working px on "
          "its shorter side.")
    print(f"{'procedure':<14}{'lesion':<16}{'start':>6}{'frames':>7}{'8px':>5}{'first':>6}{'cov':>6}{'cov8':>6}")
    for s in seeded:
        c8 = "-" if s["covered_8px"] is None else f"{s['covered_8px']:.2f}"
        print(f"{s['procedure']:<14}{s['lesion']:<16}{s['start']:>6}{s['frames']:>7}{s['frames_8px']:>5}"
              f"{'yes' if s['first'] else '':>6}{s['covered']:>6.2f}{c8:>6}")
    print(f"\nappearances >= {MIN_APPEARANCE} frames: {_share(long_runs)} covered >= 0.8; first appearances: "
          f"{_share(firsts)} strict, {_share(firsts_8)} by the 8 px rule; all appearances by the 8 px rule: "
          f"{_share(all_8)} ({np.mean(np.array(all_8) >= 0.8) if all_8 else 0:.0%})")
    print(f"targets: appearances covered >= 0.8 by the 8 px rule >= 80%: "
          f"{bool(all_8) and np.mean(np.array(all_8) >= 0.8) >= 0.8}; mean IoU >= 0.75: {mean_iou >= 0.75}; "
          f"outside < 5%: {outside < 0.05}")
    out = {"mean_iou": mean_iou, "outside_gt_fraction": outside, "tracked_frames": n,
           "first_appearances_covered": [sum(c >= 0.8 for c in firsts), len(firsts)],
           "first_appearances_covered_8px": [sum(c >= 0.8 for c in firsts_8), len(firsts_8)],
           "appearances_covered_8px": [sum(c >= 0.8 for c in all_8), len(all_8)],
           "seeded": seeded, "params": tracker.info()}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))
    return out

# --- real footage ----------------------------------------------------------------------------------


class StockTracker:
    """An OpenCV box tracker as a user would run it: it follows to the end of the sequence and never
    says the target is gone (a failed update leaves no box for that frame)."""

    def __init__(self, kind: str):
        self.name = kind

    def propagate_iter(self, frames, prompt_box, direction):
        from app.values import MaskletFrame

        it = iter(frames)
        tracker = BoxProposer(self.name, next(it), prompt_box)
        yield MaskletFrame(prompt_box, None, 1.0)
        for rgb in it:
            box = tracker.update(rgb)
            yield MaskletFrame(box, None, 0.0 if box is None else 1.0)


class HeldStill:
    name = "still"

    def propagate_iter(self, frames, prompt_box, direction):
        from app.values import MaskletFrame

        for _ in frames:
            yield MaskletFrame(prompt_box, None, 1.0)


def real_trackers(args: argparse.Namespace) -> dict:
    out = {"classical": ClassicalTracker(ClassicalParams(**json.loads(args.params)) if args.params else None),
           "mil": StockTracker("mil")}
    if stock_available("csrt"):
        out["csrt"] = StockTracker("csrt")
    else:
        print("# CSRT not installed (it needs opencv-contrib-python-headless): left out")
    out["still"] = HeldStill()
    return out


def _best_iou(box, gt_boxes) -> float:
    from app.values import box_iou

    return max((box_iou(box, g) for g in gt_boxes), default=0.0) if box is not None else 0.0


def run_real_sequence(tracker, frames: list[np.ndarray], gt: list[list]) -> dict:
    """Prompt = the largest GT region's box on the first frame; per later frame, the IoU of the
    tracker's box with the best-matching GT region (0 once the track has ended or gave no box)."""
    ious, ended, reason = [], None, None
    results = tracker.propagate_iter(iter(frames), tuple(float(v) for v in gt[0][0]), "forward")
    next(results)
    for k, result in enumerate(results, start=1):
        if result.lost:
            ended, reason = k, result.reason or "lost"
            break
        ious.append(_best_iou(result.box, gt[k]))
    ious += [0.0] * (len(frames) - 1 - len(ious))
    return {"ious": ious, "ended_at": ended, "reason": reason}


def one_frame_late(gt: list[list]) -> list[float]:
    """A reference, not a tracker (it reads the ground truth): per frame after the prompt, the IoU of
    the previous frame's GT box with this frame's. A tracker that follows the lesion from one frame to
    the next, without finding it afresh in each, scores about this at best."""
    return [_best_iou(tuple(gt[k - 1][0]), gt[k]) for k in range(1, len(gt))]


def load_real_set(root: Path, width: int) -> list[tuple[str, list[np.ndarray], list[list]]]:
    manifest = json.loads((root / "manifest.json").read_text())
    out = []
    for seq in manifest["sequences"]:
        frames, gt = [], []
        for f in seq["frames"]:
            bgr = cv2.imread(str(root / f["image"]), cv2.IMREAD_COLOR)
            s = width / bgr.shape[1]
            frames.append(cv2.cvtColor(cv2.resize(bgr, (width, round(bgr.shape[0] * s)),
                                                  interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB))
            gt.append([[v * s for v in b] for b in f["boxes"]])
        if gt and gt[0]:
            out.append((seq["name"], frames, gt))
    return out


def bench_real(args: argparse.Namespace) -> dict:
    root = Path(args.data)
    if not (root / "manifest.json").exists():
        raise SystemExit(f"{root}/manifest.json not found: build the set first with "
                         "`python benchmarks/real_devset.py --git-dir DIR --out {root}`")
    trackers = real_trackers(args)
    sequences = load_real_set(root, ClassicalParams().work_width)
    results: dict[str, dict] = {}
    for name, tracker in trackers.items():
        per_seq, t0 = {}, time.perf_counter()
        for seq, frames, gt in sequences:
            per_seq[seq] = run_real_sequence(tracker, frames, gt)
        results[name] = {"sequences": per_seq, "seconds": time.perf_counter() - t0}
    n_frames = sum(len(f) - 1 for _, f, _ in sequences)
    print(f"# bench_tracking real — {machine()}")
    print(f"# {root}: {len(sequences)} sequences, {n_frames} frames after the prompts, at width "
          f"{ClassicalParams().work_width}; prompt = the largest GT region's box on each first frame")
    print(f"{'tracker':<11}{'meanIoU':>8}{'seqIoU':>8}{'IoU>=.5':>8}{'ended':>7}{'fps':>7}  where tracks ended (frame/len: reason)")
    summary = {}
    for name, r in results.items():
        ious = [v for s in r["sequences"].values() for v in s["ious"]]
        seq_means = [float(np.mean(s["ious"])) for s in r["sequences"].values() if s["ious"]]
        ends = [(seq, s["ended_at"], s["reason"]) for seq, s in r["sequences"].items() if s["ended_at"]]
        lens = {seq: len(f) for seq, f, _ in sequences}
        where = ", ".join(f"{seq[3:]}@{k}/{lens[seq]}:{why}" for seq, k, why in ends) or "-"
        summary[name] = {"mean_iou": float(np.mean(ious)), "mean_seq_iou": float(np.mean(seq_means)),
                         "covered_05": float(np.mean(np.array(ious) >= 0.5)), "ended": len(ends),
                         "ends": ends, "per_sequence": {k: float(np.mean(v["ious"])) for k, v in r["sequences"].items()}}
        fps = (n_frames + len(sequences)) / r["seconds"]
        print(f"{name:<11}{summary[name]['mean_iou']:>8.3f}{summary[name]['mean_seq_iou']:>8.3f}"
              f"{summary[name]['covered_05']:>8.3f}{len(ends):>7}{fps:>7.0f}  {where}")
    print("\n# per sequence, mean IoU over the frames after the prompt")
    print(f"{'seq':<7}{'frames':>7}" + "".join(f"{n:>10}" for n in results))
    for seq, frames, _ in sequences:
        print(f"{seq:<7}{len(frames):>7}" + "".join(f"{summary[n]['per_sequence'][seq]:>10.3f}" for n in results))
    late = [v for _, _, gt in sequences for v in one_frame_late(gt)]
    print(f"\n# reference (reads the GT, not a tracker): the previous frame's GT box, one frame late: mean IoU "
          f"{np.mean(late):.3f}, IoU>=.5 {np.mean(np.array(late) >= 0.5):.3f}. Following from frame to frame "
          "scores about this at best; above it, a tracker must find the lesion afresh in each frame.")
    summary["one_frame_late"] = {"mean_iou": float(np.mean(late)), "covered_05": float(np.mean(np.array(late) >= 0.5))}
    stock = max((summary[n]["mean_iou"] for n in ("mil", "csrt") if n in summary), default=0.0)
    c = summary["classical"]["mean_iou"]
    print(f"\ntargets: classical mean IoU >= 0.55: {c >= 0.55} ({c:.3f}); >= best stock + 0.10: "
          f"{c >= stock + 0.10} (best stock {stock:.3f})")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="mode", required=True)
    sp = sub.add_parser("speed")
    sp.add_argument("--frames", type=int, default=150)
    sp.add_argument("--width", type=int, default=1240)
    sp.add_argument("--height", type=int, default=1080)
    ac = sub.add_parser("accuracy")
    ac.add_argument("--synth", nargs="*", help="generated procedure directories")
    ac.add_argument("--generate", type=int, default=600, help="frames per generated procedure")
    ac.add_argument("--seeds", type=int, nargs="*", default=[7, 11])
    ac.add_argument("--size", type=int, nargs=2, default=[320, 280])
    ac.add_argument("--lesions", type=int, default=3)
    ac.add_argument("--workers", type=int, default=2)
    ac.add_argument("--stride", type=int, default=1)
    ac.add_argument("--seed", choices=["import", "first"], default="import",
                    help="import: the seeds `lesionmap analyze --voc` uses (prompts.seed_prompts); "
                         "first: the first box of each appearance")
    ac.add_argument("--json", help="write the figures here")
    ac.add_argument("--params", help='ClassicalParams overrides as JSON, e.g. \'{"weak_patience": 2}\'')
    rl = sub.add_parser("real")
    rl.add_argument("--data", default=str(real_devset.DEFAULT_OUT),
                    help="the development set built by benchmarks/real_devset.py")
    rl.add_argument("--json", help="write the figures here")
    rl.add_argument("--params", help="ClassicalParams overrides as JSON")
    args = ap.parse_args()
    {"speed": bench_speed, "accuracy": bench_accuracy, "real": bench_real}[args.mode](args)


if __name__ == "__main__":
    main()
