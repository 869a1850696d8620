"""Run Alembic from code (the CLI, the server's start-up, tests). One process migrates."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config

REPO_ROOT = Path(__file__).resolve().parents[2]


def alembic_config(url: str | None = None) -> Config:
    cfg = Config(str(REPO_ROOT / "alembic.ini"))
    cfg.set_main_option("script_location", str(REPO_ROOT / "migrations"))
    cfg.attributes["configure_logging"] = False
    if url:
        cfg.attributes["url"] = url
    return cfg


def upgrade(url: str | None = None, revision: str = "head") -> None:
    from app.core.config import get_settings

    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    command.upgrade(alembic_config(url), revision)
    if url is None and revision == "head":  # the configured database: its files are in this data dir
        _adopt_legacy_artifacts(settings)


def _adopt_legacy_artifacts(settings) -> None:  # noqa: ANN001
    from app.core.db import session_scope
    from app.services.procedures import adopt_legacy_artifacts

    with session_scope() as session:
        adopt_legacy_artifacts(session, settings)


def check(url: str | None = None) -> None:
    """Raises when the models and the migrations disagree."""
    command.check(alembic_config(url))
