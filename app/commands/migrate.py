"""`lesionmap migrate`: bring the database schema to the newest revision (Alembic)."""

from __future__ import annotations

import argparse

from app.core.config import get_settings
from app.core.urls import redact_url

NAME = "migrate"
HELP = "Create or upgrade the database schema (Alembic); --check verifies models and migrations agree"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--revision", default="head")
    parser.add_argument("--check", action="store_true", help="fail if the models need a new migration")


def run(args: argparse.Namespace) -> int:
    from app.core.migrate import check, upgrade

    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(revision=args.revision)
    if args.check:
        check()
    print(f"database at {redact_url(settings.db_url)} is at {args.revision}")
    return 0
