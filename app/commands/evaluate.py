"""`lesionmap evaluate DIR --gt GTDIR [--out OUT]`: the paper's tables and figures for a run directory
written by `lesionmap analyze`, scored against a synthetic procedure written by `lesionmap synth`.

The evaluation itself is app/evaluation/run.py; this prints its headline figures. Outputs (OUT,
default DIR/evaluation/) are described in docs/evaluation.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "evaluate"
HELP = "Evaluate a run directory against synthetic ground truth (paper tables and figures)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, metavar="DIR", help="run directory written by `lesionmap analyze`")
    parser.add_argument("--gt", type=Path, required=True, metavar="GTDIR",
                        help="synthetic procedure written by `lesionmap synth` (the video DIR analysed)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default DIR/evaluation)")
    parser.add_argument("--arc-tolerance-mm", type=float, default=None,
                        help="localization tolerance in arc length (default 25 mm)")
    parser.add_argument("--depth", choices=("tracks", "procedure", "none"), default=None,
                        help="depth protocol on each track's interval (default), on the whole procedure "
                        "as one video, or not at all")
    parser.add_argument("--depth-frames", type=int, default=None, help="frames per depth video (paper: 32)")
    parser.add_argument("--depth-tracks", type=int, default=None,
                        help="at most this many tracks (the longest) as depth videos (default 6)")
    parser.add_argument("--engine", default=None,
                        help="depth engine (default: the run's config snapshot, else settings)")


def run(args: argparse.Namespace) -> int:
    from app.evaluation.run import evaluate_run

    report = evaluate_run(args, log=lambda m: print(m, file=sys.stderr))
    out = args.out or args.run_dir / "evaluation"
    s = report["sections"]
    if "rows" in s["revisit"]:
        for r in s["revisit"]["rows"]:
            print(f"revisit  {r['method']:14s} localized {r['localized_fraction']}  events {r['events']}  "
                  f"nodes {r['distinct_revisit_nodes']}  max gap {r['max_gap']}")
        for r in s["revisit"]["localization"]:
            print(f"localize {r['variant']:14s} precision {r['precision']}  recall {r['recall']}  "
                  f"withdrawal precision {r.get('returning_precision')}  recall {r.get('returning_recall')}  "
                  f"re-pass recall {r['repass_recall']} (tolerance {r['tolerance']} mm)")
    if "mean_iou" in s["tracking"]:
        t = s["tracking"]
        print(f"tracking {t['tracks']} tracks  mean IoU {t['mean_iou']}  outside GT {t['outside_gt_fraction']}  "
              f"mean coverage {t['mean_appearance_coverage']}  drift frames {t['drift_frames']}")
    if "table" in s["identity"]:
        for r in s["identity"]["table"]:
            print(f"identity @{r['threshold']:.2f}  merged {r['merged']}  queue {r['queue']}  rejected "
                  f"{r['rejected']}  mixed {r['gt_mixed_clusters']}  purity {r['purity']}  recall {r['recall']:.4f}")
    if "methods" in s["depth"]:
        for m, body in s["depth"]["methods"].items():
            o = body["overall"]
            print(f"depth    {m:18s} AbsRel {o['absrel']}  RMSE {o['rmse_mm']} mm  δ<1.25 {o['delta125']}")
    if "counts" in s["quality"]:
        print(f"quality  clean {s['quality']['clean']}  {s['quality']['counts']}")
    print(f"wrote {out / 'evaluation.json'}, {out / 'evaluation.md'}, {len(report['figures'])} figures")
    return 0
