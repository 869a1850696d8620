"""Alembic environment: the schema is SQLModel.metadata; the URL comes from lesionmap settings."""

from contextlib import contextmanager
from logging.config import fileConfig

from alembic import context
from sqlmodel import SQLModel

import app.models  # noqa: F401  (registers every table)
from app.core.db import WRITE_LOCK_KEY, make_engine

config = context.config
if config.config_file_name is not None and config.attributes.get("configure_logging", True):
    fileConfig(config.config_file_name, disable_existing_loggers=False)

target_metadata = SQLModel.metadata


def _url() -> str:
    from app.core.config import get_settings

    return config.attributes.get("url") or get_settings().db_url


def run_migrations_offline() -> None:
    context.configure(url=_url(), target_metadata=target_metadata, literal_binds=True,
                      render_as_batch=True, dialect_opts={"paramstyle": "named"})
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connectable = config.attributes.get("connection") or make_engine(_url())
    if hasattr(connectable, "connect"):
        with connectable.connect() as connection:
            with _sqlite_foreign_keys_off(connection):
                _run(connection)
    else:
        _run(connectable)


@contextmanager
def _sqlite_foreign_keys_off(connection):  # noqa: ANN001
    """A batch migration rebuilds a table by copy, drop and rename. With foreign keys on, SQLite's DROP
    deletes every row first and cascades that into the child tables. The pragma only takes effect
    outside a transaction, so it goes straight to the driver before SQLAlchemy begins one."""
    if connection.dialect.name != "sqlite":
        yield
        return
    raw = connection.connection.driver_connection
    raw.execute("PRAGMA foreign_keys=OFF")
    try:
        yield
        broken = raw.execute("PRAGMA foreign_key_check").fetchall()
        if broken:
            raise RuntimeError(f"migration left rows whose foreign keys point nowhere: {broken[:5]}")
    finally:
        raw.execute("PRAGMA foreign_keys=ON")


def _run(connection) -> None:  # noqa: ANN001
    context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True,
                      compare_type=True)
    with context.begin_transaction():
        if connection.dialect.name == "postgresql":
            # Every `serve` and `worker` migrates at start, and several may start at once. DDL is
            # transactional here, so the first to take the write lock migrates while the others wait
            # and then find the database at head (SQLite's file lock does the same). No lock timeout:
            # a long data migration must not fail the processes waiting for it.
            connection.exec_driver_sql("SET LOCAL lock_timeout = 0")
            connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({WRITE_LOCK_KEY})")
        context.run_migrations()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
