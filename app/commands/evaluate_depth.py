"""`lesionmap evaluate-depth FOLDER [FOLDER ...] --out DIR`: the paper's depth protocol on C3VD-style
folders (or synthetic procedures written by `lesionmap synth`, read through the same folder layout).

Each folder is one video: its 32 linearly spaced frames are reconstructed by the depth engine as one
interval; every evaluated frame's predicted depth is written as `.npy` (float32, frame size) so the
metrics can be recomputed by anyone; metrics.json and metrics.md hold the engine and, computed in the
same run, two baselines: a constant depth map and the photometric-only depth.

When a video's frames show the scope's black border, its field of view is found from the RGB frames
(app.pipeline.fov.border_mask), the engines get it, the `.npy` predictions are NaN outside it, and only
pixels inside it are scored; metrics.json says per video whether the mask was applied and what share
of the frame it took out (`videos.<video>.fov`). Videos without a border are scored as before."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "evaluate-depth"
HELP = "Run the depth engine on a C3VD-style folder and score it against its depth maps"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folders", nargs="+", type=Path,
                        help="C3VD-style folders (N_color.png + NNNN_depth.tiff [+ intrinsics.json]) or "
                        "synthetic procedures from `lesionmap synth`, one per video")
    parser.add_argument("--out", type=Path, required=True, help="output directory (created)")
    parser.add_argument("--engine", default=None, help="depth engine (default: settings depth_engine)")
    parser.add_argument("--frames", type=int, default=32, help="evaluated frames per video (paper: 32)")
    parser.add_argument("--save-baselines", action="store_true",
                        help="also write the baselines' depth maps as .npy")
    parser.add_argument("--as-layer3", choices=("source", "working"), default=None,
                        help="give the engines the frames as Layer 3 does from a video (4:2:0, scaled by the "
                        "decoder): at source size, or at the engine's working width (scored at the folder's size)")


def run(args: argparse.Namespace) -> int:
    from app.evaluation.depth_folders import depth_engine, evaluate_folders

    engine = depth_engine(args.engine)
    rep = evaluate_folders(args.folders, args.out, engine, args.frames, args.save_baselines,
                           log=lambda m: print(m, file=sys.stderr), as_layer3=args.as_layer3)
    for method, body in rep["methods"].items():
        o = body["overall"]
        print(f"{method:18s} AbsRel {o['absrel']:.4f}  RMSE {o['rmse_mm']:.2f} mm  delta<1.25 {o['delta125']:.4f}")
    print(f"wrote {args.out / 'metrics.json'} and {args.out / 'metrics.md'}")
    return 0
