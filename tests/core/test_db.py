"""SQLite pragmas and IMMEDIATE write transactions: concurrent writers wait instead of failing. On
PostgreSQL (LESIONMAP_TEST_DATABASE_URL) write transactions take turns the same way."""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import text
from sqlmodel import Session

from app.core.db import make_engine, write_bind


def test_pragmas(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'x.db'}")
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 1  # NORMAL
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30000


@pytest.fixture(params=["sqlite", "postgresql"])
def any_engine(request, tmp_path):
    if request.param == "sqlite":
        yield make_engine(f"sqlite:///{tmp_path / 'y.db'}")
        return
    from tests.conftest import SERVER_URL, new_database

    if not SERVER_URL:
        pytest.skip("set LESIONMAP_TEST_DATABASE_URL to a PostgreSQL server")
    engine = make_engine(new_database(SERVER_URL))
    yield engine
    engine.dispose()


def test_concurrent_read_modify_write_never_locks(any_engine):
    engine = any_engine
    with engine.begin() as conn:
        conn.execute(text("CREATE TABLE counter (n INTEGER)"))
        conn.execute(text("INSERT INTO counter VALUES (0)"))
    errors = []

    def bump():
        try:
            for _ in range(25):
                # Read then write in one transaction: the pattern that fails under deferred BEGIN.
                with Session(write_bind(engine)) as session:
                    n = session.execute(text("SELECT n FROM counter")).scalar()
                    session.execute(text("UPDATE counter SET n = :n"), {"n": n + 1})
                    session.commit()
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=bump) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    with engine.connect() as conn:
        assert conn.execute(text("SELECT n FROM counter")).scalar() == 100


def test_postgresql_takes_any_64_bit_id(any_engine):
    """An id past PostgreSQL's 32-bit INTEGER names no row; it is not a database error."""
    if any_engine.dialect.name != "postgresql":
        pytest.skip("PostgreSQL only")
    from app.core.migrate import upgrade
    from app.models import Job

    upgrade(any_engine.url.render_as_string(hide_password=False))
    with Session(any_engine) as session:
        assert session.get(Job, 2**63 - 1) is None
