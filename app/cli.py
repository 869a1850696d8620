"""lesionmap: a lesion-centred spatial record of a recorded colonoscopy.

Each subcommand lives in app/commands/<name>.py with NAME, HELP, add_arguments(parser) and
run(args) -> exit code; heavy imports stay inside run() so that `--help` is instant."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Everything the program writes is patient data (database, queue, videos, frames, artifacts, exports):
# files 0600 and directories 0700, whoever else shares the host. Set once at process start, so that
# every writer (SQLite, ffmpeg, cv2, the worker processes serve starts) inherits it.
UMASK = 0o077

COMMANDS = [
    "serve", "worker", "migrate", "createuser", "demo", "synth",
    "analyze", "evaluate", "evaluate_depth", "export", "export_patient", "sweep",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lesionmap", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module_name in COMMANDS:
        module = importlib.import_module(f"app.commands.{module_name}")
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    os.umask(UMASK)
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, FileNotFoundError) as exc:
        # Expected user errors (bad settings, missing files) get one clear line, not a traceback.
        print(f"lesionmap {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
