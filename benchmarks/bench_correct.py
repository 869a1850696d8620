"""`bench_tracking.py correct`: the oracle physician (app/evaluation/correction.py) on both real
development sets and on app.synth procedures, for re-propagation from keyframes beside linear
interpolation (CVAT's default) and a box held still, keyframes chosen the same way for all three.

Per set and method: keyframes needed per 100 frames of visibility to bring every frame of every
appearance to IoU >= 0.5 (an appearance the budget does not bring there counts the whole budget), how
many appearances the budget left short, and the mean IoU after 0, 1, 2 and 4 keyframes."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from app.evaluation.correction import methods, run_oracle
from app.evaluation.tracking import appearances
from app.pipeline.tracking.prompts import load_voc_dir, seed_prompts
from app.pipeline.video import VideoFrames

REPORT = (0, 1, 2, 4)


def synth_cases(root: Path, work_width: int, min_side_px: float = 8.0) -> list[tuple[str, list, list]]:
    """One case per seeded appearance of an app.synth procedure: from the seed's frame (the prompt the
    import makes) to the appearance's last frame, at working width; a frame's GT box counts by the 8 px
    rule (a lesion a few pixels across far down the lumen is not scored)."""
    from app.synth import load_truth

    truth = load_truth(root)
    gap = int(truth.manifest.get("config", {}).get("observation_gap_frames", 3))
    w, h = truth.size
    gt = {i: truth.boxes(i) for i in range(truth.frame_count)}
    runs = appearances(gt, 1, max_gap=gap)
    prompts = seed_prompts(load_voc_dir(truth.voc_dir, w, h, truth.frame_count), max_gap=gap, width=w, height=h)
    cases = []
    with VideoFrames(truth.video_path, work_width) as video:
        for p in prompts:
            run = next((r for r in runs.get(p.unique_id, []) if r[0] <= p.frame <= r[-1]), None)
            if run is None or run[-1] - p.frame < 2:
                continue
            frames = [rgb for _, rgb in video.frames(p.frame, run[-1] + 1)]
            s = frames[0].shape[1] / w
            boxes = []
            for i in range(p.frame, p.frame + len(frames)):
                b = [tuple(v * s for v in box) for lid, box in gt[i] if lid == p.unique_id]
                boxes.append([x for x in b if min(x[2] - x[0], x[3] - x[1]) >= min_side_px])
            if boxes[0]:
                cases.append((f"{root.name}/{p.unique_id}@{p.frame}", frames, boxes))
    return cases


def score_set(tracker, cases: list, budget: int) -> dict:
    out = {}
    for name, make in methods(tracker, cases[0][1]).items():
        del make
        t0 = time.perf_counter()
        runs = [run_oracle(methods(tracker, frames)[name](), gt, budget=budget, report=REPORT)
                for _, frames, gt in cases]
        visible = sum(r.visible for r in runs)
        needed = sum(budget if r.keyframes_needed is None else r.keyframes_needed for r in runs)
        out[name] = {"per_100_frames": 100 * needed / visible, "short": sum(r.keyframes_needed is None for r in runs),
                     "mean_iou_after": {k: float(np.mean([r.mean_iou_after[k] for r in runs])) for k in REPORT},
                     "per_case": {c[0]: r.keyframes_needed for c, r in zip(cases, runs, strict=True)},
                     "seconds": time.perf_counter() - t0, "visible": visible}
    return out


def print_set(name: str, cases: list, rows: dict) -> None:
    print(f"\n## {name}: {len(cases)} appearances, {rows['linear']['visible']} frames in view")
    print(f"{'method':<14}{'kf/100fr':>9}{'short':>6}" + "".join(f"{'IoU@' + str(k):>8}" for k in REPORT) + f"{'s':>7}")
    for method, r in rows.items():
        print(f"{method:<14}{r['per_100_frames']:>9.2f}{r['short']:>6}"
              + "".join(f"{r['mean_iou_after'][k]:>8.3f}" for k in REPORT) + f"{r['seconds']:>7.0f}")
    ratio = rows["repropagate"]["per_100_frames"] / max(rows["linear"]["per_100_frames"], 1e-9)
    print(f"re-propagation needs {ratio:.2f} x the keyframes of linear interpolation (target <= 0.5)")
    print("keyframes needed per appearance (repropagate / linear / hold; - = budget spent):")
    for case, _, _ in cases:
        cells = ["-" if rows[m]["per_case"][case] is None else str(rows[m]["per_case"][case]) for m in rows]
        print(f"  {case:<40}" + " / ".join(cells))
