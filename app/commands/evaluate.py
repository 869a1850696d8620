"""`lesionmap evaluate`: not available yet (its issue has not landed)."""

from __future__ import annotations

import argparse
import sys

NAME = "evaluate"
HELP = "Evaluate a run directory against ground truth (paper tables and figures)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    print(f"lesionmap {NAME}: not available yet", file=sys.stderr)
    return 3
