"""`lesionmap demo`: not available yet (its issue has not landed)."""

from __future__ import annotations

import argparse
import sys

NAME = "demo"
HELP = "Generate a synthetic procedure, run every stage, create a demo user and serve the UI"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    print(f"lesionmap {NAME}: not available yet", file=sys.stderr)
    return 3
