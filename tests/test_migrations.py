"""Alembic alone owns the schema: a fresh database upgrades to head and matches the models."""

from __future__ import annotations

from sqlalchemy import inspect

from app.db import make_engine
from app.migrate import check, upgrade


def test_fresh_database_upgrades_and_matches_models(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    upgrade(url)
    check(url)  # raises if autogenerate would find a difference
    tables = set(inspect(make_engine(url)).get_table_names())
    assert {"user", "procedure", "job", "registry_frame", "audit_event", "alembic_version"} <= tables


def test_downgrade_to_base_and_back(tmp_path):
    from alembic import command

    from app.migrate import alembic_config

    url = f"sqlite:///{tmp_path / 'cycle.db'}"
    upgrade(url)
    command.downgrade(alembic_config(url), "base")
    assert set(inspect(make_engine(url)).get_table_names()) <= {"alembic_version"}
    upgrade(url)
    check(url)
