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
from app.pipeline.evaluate.tracking import (  # noqa: E402
    appearances,
    evaluate_tracks,
    first_appearance,
    seeded_coverage,
)
from app.pipeline.prompts import Prompt, load_voc_dir, seed_prompts  # noqa: E402
from app.pipeline.tracking import VideoFrames, track_prompt  # noqa: E402

MIN_APPEARANCE = 10  # shorter appearances (a lesion glimpsed for a few frames) are listed, not scored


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
                if run is not None:
                    first_long = first_appearance(runs, MIN_APPEARANCE)
                    seeded.append((root.name, p.unique_id, run[0], len(run), run is first_appearance(runs),
                                   seeded_coverage(tr, gt, p.unique_id, run), run is first_long))
            rows.append((root.name, truth.frame_count, len(tracks), report, seconds))
            all_tracks_report.append(report)
    n = sum(r.tracked_frames for r in all_tracks_report)
    mean_iou = sum(r.mean_iou * r.tracked_frames for r in all_tracks_report) / n if n else 0.0
    outside = sum(r.outside_gt_fraction * r.tracked_frames for r in all_tracks_report) / n if n else 0.0
    covs = [s[5] for s in seeded]
    print(f"# bench_tracking accuracy — {machine()} — classical tracker, stride {args.stride}, seeds: {args.seed}")
    print(f"{'procedure':<14}{'frames':>7}{'tracks':>7}{'tracked':>8}{'meanIoU':>8}{'outside':>8}"
          f"{'drift':>6}{'cov>=.8':>9}{'sec':>7}")
    for name, frames, k, r, s in rows:
        mine = [c for proc, _, _, length, _, c, _ in seeded if proc == name and length >= MIN_APPEARANCE]
        share = f"{sum(c >= 0.8 for c in mine)}/{len(mine)}"
        print(f"{name:<14}{frames:>7}{k:>7}{r.tracked_frames:>8}{r.mean_iou:>8.3f}{r.outside_gt_fraction:>8.3f}"
              f"{r.drift_frames:>6}{share:>9}{s:>7.1f}")
    long_runs = [c for *_, length, _, c, _ in seeded if length >= MIN_APPEARANCE]
    firsts = [c for *_, first, c, _ in seeded if first]
    # The figure, strictly, is `firsts`: a lesion's first appearance, however short. A glimpse
    # of one or two frames (a lesion crossing the edge of the view) cannot be prompted in practice:
    # nobody draws a box on it and waits for a track, and MIN_APPEARANCE already leaves such runs
    # unscored above. The second figure takes each lesion's first appearance of at least MIN_APPEARANCE
    # frames instead; it is printed beside the strict one, never in its place.
    firsts_long = [s[5] for s in seeded if s[6]]
    print(f"{'all':<14}{'':>7}{'':>7}{n:>8}{mean_iou:>8.3f}{outside:>8.3f}{'':>6}"
          f"{f'{sum(c >= 0.8 for c in long_runs)}/{len(long_runs)}':>9}")
    print("\n# seeded appearances: coverage of the appearance's visible frames by the track seeded on it.")
    print("# An appearance is a maximal run of a lesion's GT-visible frames on the stride grid in which no gap")
    print("# exceeds the generator's observation_gap_frames (3): a brief occlusion or exit stays one appearance,")
    print("# and only its visible frames count. 'start' is the appearance's first frame; the seed box is the one")
    print("# --seed picks inside it (import: what `analyze --voc` seeds; first: its first box). 'first' marks")
    print("# the lesion's first appearance in the video (the issue's wording); 'first10' its first appearance")
    print(f"# of at least {MIN_APPEARANCE} frames (the second figure).")
    print(f"{'procedure':<14}{'lesion':<16}{'start':>6}{'frames':>7}{'first':>6}{'first10':>8}{'covered':>8}")
    for name, lesion, start, length, first, c, first_long in seeded:
        print(f"{name:<14}{lesion:<16}{start:>6}{length:>7}{'yes' if first else '':>6}"
              f"{'yes' if first_long else '':>8}{c:>8.2f}")
    print(f"\nmean coverage {np.mean(covs) if covs else 0:.3f}; appearances >= {MIN_APPEARANCE} frames: "
          f"{len(long_runs)}, mean coverage {np.mean(long_runs) if long_runs else 0:.3f}, "
          f"covered >= 0.8: {sum(c >= 0.8 for c in long_runs)}/{len(long_runs)}; first appearances: "
          f"{sum(c >= 0.8 for c in firsts)}/{len(firsts)} covered >= 0.8 (mean {np.mean(firsts) if firsts else 0:.3f}); "
          f"first appearances of >= {MIN_APPEARANCE} frames: {sum(c >= 0.8 for c in firsts_long)}/{len(firsts_long)} "
          f"covered >= 0.8 (mean {np.mean(firsts_long) if firsts_long else 0:.3f})")
    print(f"targets: mean IoU >= 0.7: {mean_iou >= 0.7}; outside < 5%: {outside < 0.05}; "
          f"every appearance >= {MIN_APPEARANCE} frames covered >= 0.8: {all(c >= 0.8 for c in long_runs)}; "
          f"every first appearance covered >= 0.8: {all(c >= 0.8 for c in firsts)} (strict), "
          f"{all(c >= 0.8 for c in firsts_long)} (first of >= {MIN_APPEARANCE} frames)")
    out = {"mean_iou": mean_iou, "outside_gt_fraction": outside, "tracked_frames": n,
           "first_appearances_covered": [sum(c >= 0.8 for c in firsts), len(firsts)],
           "first_long_appearances_covered": [sum(c >= 0.8 for c in firsts_long), len(firsts_long)],
           "seeded": seeded, "params": tracker.info()}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))
    return out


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
    args = ap.parse_args()
    bench_speed(args) if args.mode == "speed" else bench_accuracy(args)


if __name__ == "__main__":
    main()
