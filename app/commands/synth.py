"""`lesionmap synth`: not available yet (its issue has not landed)."""

from __future__ import annotations

import argparse
import sys

NAME = "synth"
HELP = "Render a synthetic colonoscopy procedure with full ground truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    print(f"lesionmap {NAME}: not available yet", file=sys.stderr)
    return 3
