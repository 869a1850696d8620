"""Layer 2 benchmark: tracking speed of the default engine, accuracy on synthetic procedures, and both real sets.

    python benchmarks/bench_tracking.py speed [--frames 150] [--width 1240 --height 1080]
        tracked frames per second (decode + track, one prompt, both directions) against a
        decode-only baseline of the same frames at the same working width.
    python benchmarks/bench_tracking.py accuracy --synth DIR [DIR ...] [--stride 1]
    python benchmarks/bench_tracking.py accuracy --generate 600 --seeds 7 11 [--size 320 280]
        prompts from each procedure's VOC directory (the import path of the pipeline), one seed at the
        first box of every appearance; tracks evaluated against the ground-truth boxes (evaluation
        only). Prints mean IoU over tracked frames, the share of tracked frames outside every GT box,
        and per appearance the share of its visible frames covered by the track seeded on it.
    python benchmarks/bench_tracking.py real [--data ~/.cache/lesionmap/cvc-dev] [--kumc ~/.cache/lesionmap/kumc-dev]
        both real development sets (CVC-ClinicDB sequences 1-14, built by benchmarks/real_devset.py;
        the KUMC clip, built by benchmarks/kumc_devset.py), side by side in one run: the project's
        engine (the settings' default), the classical engine, NanoTrack v2 alone, OpenCV TrackerCSRT
        and TrackerMIL, a box held still, and the one-frame-late GT reference. Prompt = the lesion's
        first GT box. Per set: mean IoU, the share of frames at IoU >= 0.5, and the wrong-box rate.
    python benchmarks/bench_tracking.py correct [--data ...] [--kumc ...] [--synth DIR ...] [--budget 20]
        the oracle physician (benchmarks/bench_correct.py): keyframes per 100 frames of visibility to
        bring every frame to IoU >= 0.5, and mean IoU after 1, 2 and 4 keyframes, for re-propagation
        beside linear interpolation and a box held still.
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
import kumc_devset  # noqa: E402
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


def default_tracker():
    """The engine a procedure runs with (settings' LESIONMAP_TRACKER_ENGINE, nanotrack by default)."""
    from app.core.config import Settings
    from app.engines.load import load_engine

    return load_engine("tracker", Settings())


def bench_speed(args: argparse.Namespace) -> None:
    tracker = default_tracker()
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
    print(f"{'decode + ' + tracker.name + ' track':<28}{n:>8}{t_trk:>10.2f}{n / t_trk:>10.1f}")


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

    tracker = ClassicalTracker(ClassicalParams(**json.loads(args.params))) if args.params else default_tracker()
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
    print(f"# bench_tracking accuracy — {machine()} — {tracker.name} tracker, stride {args.stride}, seeds: {args.seed}")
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
    """A box tracker as a user would run it (OpenCV's CSRT or MIL, or NanoTrack v2 alone): it follows
    to the end of the clip and never says the target is gone (a failed update leaves no box)."""

    def __init__(self, kind: str):
        self.name = kind

    def propagate_iter(self, frames, prompt_box, direction):
        from app.values import MaskletFrame

        it = iter(frames)
        first = next(it)
        if self.name == "nanotrack":
            from app.engines.tracker.nanotrack_files import SHIPPED_DIR, create_tracker

            tracker = create_tracker(SHIPPED_DIR)
            x0, y0, x1, y1 = prompt_box
            tracker.init(cv2.cvtColor(first, cv2.COLOR_RGB2BGR),
                         (int(round(x0)), int(round(y0)), max(1, int(round(x1 - x0))), max(1, int(round(y1 - y0)))))

            def update(rgb):
                ok, (x, y, w, h) = tracker.update(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
                return (float(x), float(y), float(x + w), float(y + h)) if ok and w > 0 and h > 0 else None
        else:
            update = BoxProposer(self.name, first, prompt_box).update
        yield MaskletFrame(prompt_box, None, 1.0)
        for rgb in it:
            box = update(rgb)
            yield MaskletFrame(box, None, 0.0 if box is None else 1.0)


class HeldStill:
    name = "still"

    def propagate_iter(self, frames, prompt_box, direction):
        from app.values import MaskletFrame

        for _ in frames:
            yield MaskletFrame(prompt_box, None, 1.0)


def real_trackers(args: argparse.Namespace) -> dict:
    """The project's engine first (the settings' default), then the others it is measured beside."""
    project = default_tracker()
    out = {f"lesionmap ({project.name})": project}
    if project.name != "classical":
        out["classical"] = ClassicalTracker()
    out["nanotrack"] = StockTracker("nanotrack")
    if stock_available("csrt"):
        out["csrt"] = StockTracker("csrt")
    else:
        print("# CSRT not installed (it needs opencv-contrib-python-headless): left out")
    out["mil"] = StockTracker("mil")
    out["still"] = HeldStill()
    return out


def _best_iou(box, gt_boxes) -> float:
    from app.values import box_iou

    return max((box_iou(box, g) for g in gt_boxes), default=0.0) if box is not None else 0.0


WRONG_IOU = 0.1  # a box reported as the lesion that overlaps it less than this is a wrong box


def run_real_sequence(tracker, frames: list[np.ndarray], gt: list[list]) -> dict:
    """Prompt = gt[0][0]; per later frame k, gt[k] lists the boxes that count as the lesion (several
    where the set cannot tell the polyps apart, none where the lesion is out of view).

    ious: per later frame where the lesion is in view, the IoU of the reported box with the best
    matching GT box (0 where the track reported no box: it ended, or marked the frame missing).
    wrong: per later frame, whether the track reported a box there that is not the lesion (IoU below
    WRONG_IOU, or any box where the lesion is out of view)."""
    ious, wrong, ended, reason, missing = [], [], None, None, 0
    results = tracker.propagate_iter(iter(frames), tuple(float(v) for v in gt[0][0]), "forward")
    next(results)
    k = 0
    for k, result in enumerate(results, start=1):
        if result.lost:
            ended, reason = k, result.reason or "lost"
            break
        reported = result.box is not None and not result.missing
        missing += int(result.missing)
        iou = _best_iou(result.box, gt[k]) if reported else 0.0
        if gt[k]:
            ious.append(iou)
        wrong.append(reported and iou < WRONG_IOU)
    rest = range((ended if ended is not None else k + 1), len(frames))
    ious += [0.0 for j in rest if gt[j]]
    wrong += [False for _ in rest]
    return {"ious": ious, "wrong": wrong, "ended_at": ended, "reason": reason, "missing": missing}


def one_frame_late(gt: list[list]) -> list[float]:
    """A reference, not a tracker (it reads the ground truth): per frame after the prompt where the
    lesion is in view, the IoU of the last GT box before it with this frame's. A tracker that follows
    the lesion from one frame to the next, without finding it afresh in each, scores about this at best."""
    out, last = [], tuple(gt[0][0])
    for k in range(1, len(gt)):
        if gt[k]:
            out.append(_best_iou(last, gt[k]))
            last = tuple(gt[k][0])
    return out


def _scaled(bgr: np.ndarray, width: int) -> tuple[np.ndarray, float]:
    s = width / bgr.shape[1]
    rgb = cv2.cvtColor(cv2.resize(bgr, (width, round(bgr.shape[0] * s)), interpolation=cv2.INTER_AREA),
                       cv2.COLOR_BGR2RGB)
    return rgb, s


def load_real_set(root: Path, width: int) -> list[tuple[str, list[np.ndarray], list[list]]]:
    """CVC-ClinicDB sequences (benchmarks/real_devset.py): per frame every polyp region's box counts
    as the lesion (the set does not say which region is which polyp)."""
    manifest = json.loads((root / "manifest.json").read_text())
    out = []
    for seq in manifest["sequences"]:
        frames, gt = [], []
        for f in seq["frames"]:
            rgb, s = _scaled(cv2.imread(str(root / f["image"]), cv2.IMREAD_COLOR), width)
            frames.append(rgb)
            gt.append([[v * s for v in b] for b in f["boxes"]])
        if gt and gt[0]:
            out.append((seq["name"], frames, gt))
    return out


def load_kumc_set(root: Path, width: int) -> list[tuple[str, list[np.ndarray], list[list]]]:
    """The KUMC clip (benchmarks/kumc_devset.py), one case per lesion, prompted on the lesion's first
    box; frames where it is out of view have no GT box."""
    manifest = json.loads((root / "manifest.json").read_text())
    frames, scale = [], 1.0
    for f in manifest["frames"]:
        rgb, scale = _scaled(cv2.imread(str(root / f["image"]), cv2.IMREAD_COLOR), width)
        frames.append(rgb)
    out = []
    for lesion in manifest["lesions"]:
        gt = [[[v * scale for v in f["boxes"][lesion]]] if f["boxes"].get(lesion) else [] for f in manifest["frames"]]
        start = next(i for i, g in enumerate(gt) if g)
        out.append((f"lesion {lesion}", frames[start:], gt[start:]))
    return out


def _real_sets(args: argparse.Namespace, width: int) -> list[tuple[str, list]]:
    sets = []
    for name, root, builder, loader in (("CVC-ClinicDB 1-14", args.data, "real_devset.py", load_real_set),
                                        ("KUMC clip", args.kumc, "kumc_devset.py", load_kumc_set)):
        root = Path(root)
        if not (root / "manifest.json").exists():
            print(f"# {name}: {root}/manifest.json not found, left out: build it with "
                  f"`python benchmarks/{builder} --git-dir DIR --out {root}`")
            continue
        sets.append((name, loader(root, width)))
    if not sets:
        raise SystemExit("no real development set found (see shared/reference/real-data.md)")
    return sets


def _summary(cases: dict[str, dict]) -> dict:
    ious = [v for c in cases.values() for v in c["ious"]]
    wrong = [v for c in cases.values() for v in c["wrong"]]
    return {"mean_iou": float(np.mean(ious)) if ious else 0.0,
            "covered_05": float(np.mean(np.array(ious) >= 0.5)) if ious else 0.0,
            "wrong_box_rate": float(np.mean(wrong)) if wrong else 0.0,
            "ended": sum(c["ended_at"] is not None for c in cases.values()),
            "missing": sum(c["missing"] for c in cases.values()),
            "per_case": {k: {"mean_iou": float(np.mean(c["ious"])) if c["ious"] else 0.0,
                             "wrong_box_rate": float(np.mean(c["wrong"])) if c["wrong"] else 0.0,
                             "ended_at": c["ended_at"], "reason": c["reason"]} for k, c in cases.items()}}


def bench_real(args: argparse.Namespace) -> dict:
    trackers = real_trackers(args)
    # every tracker sees the frames at the project engine's working width
    width = getattr(next(iter(trackers.values())), "work_width", ClassicalParams().work_width)
    sets = _real_sets(args, width)
    print(f"# bench_tracking real — {machine()}")
    print(f"# frames at width {width}; prompt = the lesion's first GT box (the largest region's on CVC); "
          f"mean IoU over the later frames where the lesion is in view (0 where no box was reported); "
          f"wrong = the share of later frames with a reported box of IoU < {WRONG_IOU} (any box while the "
          "lesion is out of view)")
    summary: dict = {}
    for set_name, cases in sets:
        n_frames = sum(len(f) - 1 for _, f, _ in cases)
        print(f"\n## {set_name}: {len(cases)} cases, {n_frames} frames after the prompts")
        print(f"{'tracker':<24}{'meanIoU':>8}{'IoU>=.5':>8}{'wrong':>7}{'ended':>6}{'lost':>5}{'fps':>6}")
        rows: dict[str, dict] = {}
        for name, tracker in trackers.items():
            t0 = time.perf_counter()
            per = {case: run_real_sequence(tracker, frames, gt) for case, frames, gt in cases}
            fps = (n_frames + len(cases)) / (time.perf_counter() - t0)
            rows[name] = _summary(per)
            r = rows[name]
            print(f"{name:<24}{r['mean_iou']:>8.3f}{r['covered_05']:>8.3f}{r['wrong_box_rate']:>7.3f}"
                  f"{r['ended']:>6}{r['missing']:>5}{fps:>6.0f}")
        late = [v for _, _, gt in cases for v in one_frame_late(gt)]
        rows["one_frame_late"] = {"mean_iou": float(np.mean(late)), "covered_05": float(np.mean(np.array(late) >= 0.5))}
        print(f"{'one frame late (GT ref)':<24}{rows['one_frame_late']['mean_iou']:>8.3f}"
              f"{rows['one_frame_late']['covered_05']:>8.3f}")
        print(f"{'case':<12}" + "".join(f"{n.split(' ')[0][:10]:>11}" for n in trackers) + "   (mean IoU / wrong; end)")
        for case, _, _ in cases:
            cells = []
            for n in trackers:
                c = rows[n]["per_case"][case]
                cells.append(f"{c['mean_iou']:.2f}/{c['wrong_box_rate']:.2f}{'e' if c['ended_at'] else ' '}")
            print(f"{case:<12}" + "".join(f"{c:>11}" for c in cells))
        summary[set_name] = rows
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))
    return summary


def bench_correct(args: argparse.Namespace) -> dict:
    import bench_correct as bc

    tracker = default_tracker()
    sets = _real_sets(args, tracker.work_width) if not args.synth_only else []
    sets += [(f"app.synth {Path(d).name}", bc.synth_cases(Path(d), tracker.work_width)) for d in args.synth or []]
    print(f"# bench_tracking correct — {machine()} — {tracker.name} tracker, budget {args.budget} keyframes; "
          "the oracle adds a keyframe (the GT box) at the worst frame until every frame has IoU >= 0.5")
    summary = {}
    for name, cases in sets:
        summary[name] = bc.score_set(tracker, cases, args.budget)
        bc.print_set(name, cases, summary[name])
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
    ac.add_argument("--params", help='run the classical tracker with these ClassicalParams overrides (JSON), '
                                     'e.g. \'{"patience": 2}\'')
    rl = sub.add_parser("real")
    rl.add_argument("--data", default=str(real_devset.DEFAULT_OUT),
                    help="CVC-ClinicDB sequences 1-14, built by benchmarks/real_devset.py")
    rl.add_argument("--kumc", default=str(kumc_devset.DEFAULT_OUT),
                    help="the KUMC clip, built by benchmarks/kumc_devset.py")
    rl.add_argument("--json", help="write the figures here")
    co = sub.add_parser("correct")
    co.add_argument("--data", default=str(real_devset.DEFAULT_OUT))
    co.add_argument("--kumc", default=str(kumc_devset.DEFAULT_OUT))
    co.add_argument("--synth", nargs="*", help="app.synth procedure directories (lesionmap synth ...)")
    co.add_argument("--synth-only", action="store_true", help="leave the real sets out")
    co.add_argument("--budget", type=int, default=20, help="keyframes the oracle may add per appearance")
    co.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    {"speed": bench_speed, "accuracy": bench_accuracy, "real": bench_real, "correct": bench_correct}[args.mode](args)


if __name__ == "__main__":
    main()
