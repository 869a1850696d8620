"""Test settings are fixed before anything from app is imported: a throw-away data directory and
huey in immediate mode (jobs run in-process, synchronously)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

_DATA = Path(tempfile.mkdtemp(prefix="lesionmap-test-"))
os.environ["LESIONMAP_DATA_DIR"] = str(_DATA)
os.environ["LESIONMAP_QUEUE_BACKEND"] = "immediate"
os.environ.setdefault("LESIONMAP_ENV", "development")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return _DATA


@pytest.fixture(scope="session", autouse=True)
def _migrated(data_dir: Path) -> None:
    from app.migrate import upgrade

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
