"""`lesionmap analyze VIDEO --out DIR`: every stage headless; writes each layer's JSON and record.json."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "analyze"
HELP = "Run ingest and every pipeline layer headless on a video and write a run directory (JSON)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", type=Path)
    parser.add_argument("--out", type=Path, required=True, help="run directory to write")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--prompts", type=Path, help='JSON prompt file: [{"frame": int, "box": [x0,y0,x1,y1], "label": str?}]')
    source.add_argument("--voc", type=Path, help="directory of PASCAL VOC XML files (REAL-Colon style)")
    parser.add_argument("--propose", action="store_true",
                        help="also search each track's lesion elsewhere in the video and write proposals.json")
    parser.add_argument("--keyframes", type=Path,
                        help='JSON keyframe file, applied after the pipeline as a physician\'s corrections: '
                             '[{"track": id, "frame": int, "box": [x0,y0,x1,y1]}] (track ids 1, 2, ... in prompt frame order)')
    parser.add_argument("--config", type=Path, help="JSON object of settings fields (overrides LESIONMAP_ variables)")


def run(args: argparse.Namespace) -> int:
    from app.commands.progress import TerminalProgress
    from app.core.config import Settings, load_config_file
    from app.stages.in_process import analyze

    if not args.video.is_file():
        raise FileNotFoundError(f"no video at {args.video}")
    settings = Settings(**(load_config_file(args.config) if args.config else {}))
    with TerminalProgress() as progress:
        record = analyze(args.video, args.out, settings, progress.report, progress.done, prompts=args.prompts,
                         voc=args.voc, propose=args.propose, keyframes=args.keyframes)
    print(f"wrote {args.out}: {len(record['lesions'])} lesion(s), record.json valid")
    return 0
