"""Database engine and sessions: SQLite (the embedded default) or PostgreSQL (scale-out, psycopg 3).

SQLite runs in WAL mode with foreign keys on, synchronous=NORMAL and a busy timeout. Write
transactions begin IMMEDIATE: a deferred transaction that later writes can fail with "database is
locked" without waiting on the busy timeout, which is exactly the web-app-plus-workers case.

PostgreSQL keeps the same contract: a write transaction first takes one transaction-scoped advisory
lock, so write transactions still take turns. The app's read-modify-write code (a job moving from
queued to running, a decision checked against the log, a throttle count) was written for that
serial order; under READ COMMITTED alone two workers could both read a job as queued and both run
it. Writes are short (stages compute outside them), so the one writer at a time costs little, and
reads never wait. Lock waits give up after the same time as SQLite's busy timeout."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

from sqlalchemy import Engine, event, types
from sqlmodel import Session, create_engine

from app.core.config import get_settings

BUSY_TIMEOUT_S = 30
_BEGIN_OPTION = "lesionmap_begin"


def _sqlite_setup(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn, _record) -> None:  # noqa: ANN001
        # Take transaction control away from pysqlite so that BEGIN is ours to issue.
        dbapi_conn.isolation_level = None
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_S * 1000}")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn) -> None:  # noqa: ANN001
        mode = conn.get_execution_options().get(_BEGIN_OPTION, "DEFERRED")
        conn.exec_driver_sql(f"BEGIN {mode}")


# The key of the one advisory lock that write transactions take on PostgreSQL (any 64-bit number that
# nothing else sharing the database uses: "lesionmap" in ASCII, truncated).
WRITE_LOCK_KEY = 0x6C6573696F6E6D61


class _UncastInteger(types.Integer):
    """psycopg's dialect casts every integer parameter to INTEGER (32-bit on PostgreSQL), so a
    well-formed 64-bit id or offset from a request (the API accepts any; SQLite's columns are 64-bit)
    failed as "integer out of range" instead of naming no row. Uncast, psycopg sends it as int8 when
    it needs to, and PostgreSQL compares int4 columns with int8 values exactly."""

    render_bind_cast = False


def _postgresql_setup(engine: Engine) -> None:
    engine.dialect.colspecs = {**engine.dialect.colspecs, types.Integer: _UncastInteger}

    @event.listens_for(engine, "begin")
    def _on_begin(conn) -> None:  # noqa: ANN001
        if conn.get_execution_options().get(_BEGIN_OPTION) == "IMMEDIATE":
            conn.exec_driver_sql(f"SELECT pg_advisory_xact_lock({WRITE_LOCK_KEY})")


def make_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_S})
        _sqlite_setup(engine)
        return engine
    if url.startswith("postgresql"):
        # UTC sessions: timestamps print and cast the same whatever the server's zone; lock_timeout is
        # SQLite's busy timeout (a stuck writer fails the waiting request instead of hanging it).
        engine = create_engine(url, pool_pre_ping=True, connect_args={
            "options": f"-c timezone=UTC -c lock_timeout={BUSY_TIMEOUT_S * 1000}"})
        _postgresql_setup(engine)
        return engine
    return create_engine(url, pool_pre_ping=True)


@lru_cache
def get_engine() -> Engine:
    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    return make_engine(settings.db_url)


def write_bind(engine: Engine) -> Engine:
    return engine.execution_options(**{_BEGIN_OPTION: "IMMEDIATE"})


@contextmanager
def session_scope(write: bool = True) -> Iterator[Session]:
    """A session for workers and the CLI: commits on success, rolls back on error."""
    engine = get_engine()
    with Session(write_bind(engine) if write else engine, expire_on_commit=False) as session:
        try:
            yield session
            session.commit()
        except BaseException:
            session.rollback()
            raise
