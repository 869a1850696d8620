"""`lesionmap synth OUT`: render a synthetic colonoscopy procedure with full ground truth."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

NAME = "synth"
HELP = "Render a synthetic colonoscopy procedure with full ground truth"


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size must look like 640x540, not {text!r}") from exc
    if w < 32 or h < 32 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError("width and height must be even and at least 32")
    return w, h


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number of mm, not {text!r}") from exc
    if not v > 0:
        raise argparse.ArgumentTypeError("must be positive")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="output directory (created)")
    parser.add_argument("--frames", type=int, default=None,
                        help="frames (default 200; with --same-colon-as: the earlier's times 0.8-1.25)")
    parser.add_argument("--size", type=_size, default=(256, 256), help="WIDTHxHEIGHT, e.g. 640x540")
    parser.add_argument("--lesions", type=int, default=3)
    parser.add_argument("--seed", type=int, default=None, help="default 7; with --same-colon-as: DIR's seed + 1")
    parser.add_argument("--fps", type=float, default=25.0)
    parser.add_argument("--speed", choices=("realistic", "fast"), default="realistic",
                        help="camera speed: realistic (the default; withdraws at --mm-per-frame) or fast (the "
                             "generator's first speed, about 1 mm per withdrawal frame, several times real video; "
                             "for quick tests)")
    parser.add_argument("--mm-per-frame", type=_positive, default=None,
                        help="with --speed realistic: mean camera travel along the colon per withdrawal frame, "
                             "mm (default 0.2: a 6-minute withdrawal at 25 fps over 1.4 m); the colon is as long "
                             "as the frames cover at this speed")
    parser.add_argument("--length-mm", type=float, default=None,
                        help="colon length (default: what the frames cover at the camera speed)")
    parser.add_argument("--look", default="default", choices=("default", "coarse", "glossy", "pale"),
                        help="look family of mucosa, texture and light (app/synth/looks.py); 'pale' is kept out "
                             "of Layer 1's tuning")
    parser.add_argument("--video-id", default=None, help="video id; lesion ids are <video-id>_<n>")
    parser.add_argument("--workers", type=int, default=1, help="render processes (output is the same)")
    parser.add_argument("--same-colon-as", type=Path, default=None, metavar="DIR",
                        help="render a second examination of DIR's colon: same anatomy and lesions, a new path, "
                             "speed, light, preparation and scope roll, some lesions grown, removed or new; --seed "
                             "draws these (default: DIR's seed + 1); size and lesions come from DIR "
                             "(docs/synth-format.md)")
    parser.add_argument("--preview", action="store_true", help="also write preview.png, a contact sheet")
    parser.add_argument("--preview-only", action="store_true",
                        help="only the contact sheet (renders a few frames in memory, no video)")


def run(args: argparse.Namespace) -> int:
    from app.synth import SynthConfig, generate
    from app.synth.preview import contact_sheet

    if args.same_colon_as is not None:
        return _followup(args)
    w, h = args.size
    if args.speed == "fast" and args.mm_per_frame is not None:
        raise SystemExit("lesionmap synth: --mm-per-frame sets the realistic speed; leave it out with --speed fast")
    cfg = SynthConfig(frames=args.frames or 200, width=w, height=h, lesions=args.lesions, seed=7 if args.seed is None else args.seed,
                      fps=args.fps, speed=args.speed, withdrawal_mm_per_frame=args.mm_per_frame,
                      colon_length_mm=args.length_mm, video_id=args.video_id, workers=max(1, args.workers),
                      look=args.look)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if not args.preview_only:
        truth = generate(cfg, args.out)
        m = truth.manifest
        dt = time.perf_counter() - t0
        print(f"wrote {truth.frame_count} frames {w}x{h} to {args.out} in {dt:.1f} s "
              f"({truth.frame_count / dt:.1f} fps); lesions {len(truth.lesion_ids)}, "
              f"insertion ends at frame {m['path']['insertion_end_frame']}, "
              f"places revisited {m['places']['revisited']}/{m['places']['count']}")
        wd = m["path"]["withdrawal_mm_per_frame"]
        print(f"camera ({cfg.speed}): colon {m['colon']['length_mm']:.0f} mm, withdrawal {wd['mean']:.3f} mm/frame "
              f"(p95 {wd['p95']:.3f}, max {wd['max']:.2f})")
    if args.preview or args.preview_only:
        png = contact_sheet(cfg, args.out / "preview.png")
        print(f"preview: {png}", file=sys.stderr)
    return 0


def _followup(args: argparse.Namespace) -> int:
    from app.synth.followup import SECTION, generate_followup
    from app.synth.truth import load_truth

    try:
        load_truth(args.same_colon_as)
    except (OSError, ValueError, KeyError) as exc:
        raise SystemExit(f"lesionmap synth: --same-colon-as {args.same_colon_as}: not an app.synth procedure ({exc})") from None
    t0 = time.perf_counter()
    try:
        truth = generate_followup(args.same_colon_as, args.out, args.seed, args.frames, max(1, args.workers))
    except ValueError as exc:
        raise SystemExit(f"lesionmap synth: {exc}") from None
    section = truth.manifest[SECTION]["lesions"]
    print(f"wrote a second examination of {args.same_colon_as}'s colon: {truth.frame_count} frames to {args.out} "
          f"in {time.perf_counter() - t0:.1f} s; lesions kept {len(section['same'])}, grown {len(section['grown'])}, "
          f"removed {len(section['removed'])}, new {len(section['new'])}")
    return 0
