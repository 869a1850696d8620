"""`lesionmap sweep`: report and remove files under the data directory that no row owns (see
app/services/sweep.py); `--dry-run` only reports."""

from __future__ import annotations

import argparse

from app.core.config import get_settings

NAME = "sweep"
HELP = "Report and remove orphaned files: videos no procedure holds, artifacts of deleted procedures, expired uploads"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dry-run", action="store_true", help="list what would be removed and remove nothing")


def sweep(dry_run: bool) -> list[str]:
    """The report's lines, after removing (unless `dry_run`)."""
    from app.core.db import session_scope
    from app.services.sweep import find_orphans, remove, report

    settings = get_settings()
    with session_scope(write=False) as session:
        orphans = find_orphans(session, settings)
    if not dry_run:
        orphans = remove(orphans)
    return report(orphans, settings.data_dir, removed=not dry_run)


def run(args: argparse.Namespace) -> int:
    from app.core.migrate import upgrade

    upgrade()
    for line in sweep(args.dry_run):
        print(line)
    return 0
