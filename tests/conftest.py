"""Test settings are fixed before anything from app is imported: a throw-away data directory and
huey in immediate mode (jobs run in-process, synchronously).

The database is a SQLite file in that directory, or, with LESIONMAP_TEST_DATABASE_URL naming a
PostgreSQL server (`postgresql+psycopg://user@127.0.0.1:5432/postgres`, a user that may create
databases), a fresh database on it that is dropped at the end (scripts/test-scaleout.sh sets it)."""

from __future__ import annotations

import atexit
import os
import tempfile
import uuid
from pathlib import Path

_DATA = Path(tempfile.mkdtemp(prefix="lesionmap-test-"))
os.environ["LESIONMAP_DATA_DIR"] = str(_DATA)
os.environ["LESIONMAP_QUEUE_BACKEND"] = "immediate"
os.environ.setdefault("LESIONMAP_ENV", "development")
SERVER_URL = os.environ.get("LESIONMAP_TEST_DATABASE_URL") or None


def new_database(server_url: str) -> str:
    """Create an empty database on the server; returns its URL. It is dropped when the tests end."""
    from sqlalchemy import create_engine, make_url

    name = f"lesionmap_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(server_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    admin.dispose()

    def drop() -> None:
        engine = create_engine(server_url, isolation_level="AUTOCOMMIT")
        with engine.connect() as conn:
            conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        engine.dispose()

    atexit.register(drop)
    return make_url(server_url).set(database=name).render_as_string(hide_password=False)


if SERVER_URL:
    os.environ["LESIONMAP_DATABASE_URL"] = new_database(SERVER_URL)
else:
    os.environ.pop("LESIONMAP_DATABASE_URL", None)  # a developer's own setting never meets the tests

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return _DATA


@pytest.fixture
def fresh_db_url(tmp_path) -> str:
    """An empty database of the kind the tests run on (SQLite file, or a new PostgreSQL database)."""
    return new_database(SERVER_URL) if SERVER_URL else f"sqlite:///{tmp_path / 'fresh.db'}"


@pytest.fixture(scope="session", autouse=True)
def _migrated(data_dir: Path) -> None:
    from app.core.migrate import upgrade

    upgrade()


@pytest.fixture
def app():
    from app.main import create_app

    return create_app()


@pytest.fixture
def anon(app):
    from fastapi.testclient import TestClient

    with TestClient(app, follow_redirects=False) as client:
        yield client


@pytest.fixture
def client(app):
    """Logged in as a physician, with the CSRF header set."""
    from fastapi.testclient import TestClient

    from tests.utils.users import login, new_user

    with TestClient(app, follow_redirects=False) as client:
        login(client, new_user("physician"))
        yield client
