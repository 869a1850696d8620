"""lesionmap: a lesion-centred spatial record of a recorded colonoscopy.

Each subcommand lives in app/commands/<name>.py with NAME, HELP, add_arguments(parser) and
run(args) -> exit code; heavy imports stay inside run() so that `--help` is instant."""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = [
    "serve", "worker", "migrate", "createuser", "demo", "synth",
    "analyze", "evaluate", "evaluate_depth", "export",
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
