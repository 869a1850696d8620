"""Alembic alone owns the schema: a fresh database upgrades to head and matches the models. Each test
runs on the database the suite runs on: SQLite, or PostgreSQL with LESIONMAP_TEST_DATABASE_URL."""

from __future__ import annotations

from sqlalchemy import inspect

from app.core.db import make_engine
from app.core.migrate import check, upgrade


def test_fresh_database_upgrades_and_matches_models(fresh_db_url):
    url = fresh_db_url
    upgrade(url)
    check(url)  # raises if autogenerate would find a difference
    tables = set(inspect(make_engine(url)).get_table_names())
    assert {"user", "procedure", "job", "registry_frame", "audit_event", "alembic_version"} <= tables
    assert _tables_reusing_ids(url) == []


def _tables_reusing_ids(url: str) -> list[str]:
    """Tables whose integer id the database would hand out again after a delete: on SQLite those
    without AUTOINCREMENT, on PostgreSQL those whose id has no sequence (a sequence never goes back)."""
    from sqlalchemy import text
    from sqlmodel import SQLModel

    import app.models  # noqa: F401

    surrogate = [t.name for t in SQLModel.metadata.sorted_tables
                 if [c.name for c in t.primary_key.columns] == ["id"]]
    engine = make_engine(url)
    with engine.connect() as conn:
        if engine.dialect.name == "postgresql":
            return sorted(t for t in surrogate if conn.execute(
                text("SELECT pg_get_serial_sequence(:t, 'id')"), {"t": f'"{t}"'}).scalar() is None)
        ddl = dict(conn.execute(text("SELECT name, sql FROM sqlite_master WHERE type = 'table'")).all())
    return sorted(t for t in surrogate if "AUTOINCREMENT" not in ddl[t])


def test_downgrade_to_base_and_back(fresh_db_url):
    from alembic import command

    from app.core.migrate import alembic_config

    url = fresh_db_url
    upgrade(url)
    command.downgrade(alembic_config(url), "base")
    inspector = inspect(make_engine(url))
    assert set(inspector.get_table_names()) <= {"alembic_version"}
    if inspector.dialect.name == "postgresql":
        assert inspector.get_enums() == []  # enum types outlive their tables unless dropped
    upgrade(url)
    check(url)


def _insert(conn, table: str, key: str = "id", **values) -> int:
    """Insert one row; returns its `key` column (lastrowid is SQLite's alone)."""
    from sqlalchemy import text

    cols = ", ".join(f'"{k}"' for k in values)
    marks = ", ".join(f":{k}" for k in values)
    return conn.execute(text(f'INSERT INTO "{table}" ({cols}) VALUES ({marks}) RETURNING "{key}"'), values).scalar()


def test_integrity_upgrade_keeps_rows_and_stops_id_reuse(fresh_db_url):
    """0006 rebuilds every table with a surrogate id; dropping the old copy must cascade nothing."""
    from sqlalchemy import text

    url = fresh_db_url
    upgrade(url, "0005_identity")
    engine = make_engine(url)
    now = "2026-12-01 10:00:00.000000"
    with engine.begin() as conn:
        uid = _insert(conn, "user", email="a@b.c", full_name="", role="physician", is_active=True,
                      hashed_password="x", created_at=now)
        pid = _insert(conn, "procedure", name="p", owner_id=uid, video_file="v.mp4", original_filename="v.mp4",
                      sha256="0" * 64, size_bytes=1, fps=25.0, frame_count=10, width=8, height=8, codec="h264",
                      stride=1, status="ready", created_at=now)
        track = dict(procedure_id=pid, tracked_frames=5, stride=1, source_width=8, source_height=8, work_width=8,
                     work_height=8, quality="{}", nodes="{}", ended="{}", engine_name="e", engine_version="1",
                     created_at=now, first_frame=2, last_frame=6)
        t1 = _insert(conn, "track", **track)
        t2 = _insert(conn, "track", **track)
        _insert(conn, "track_frame", key="track_id", track_id=t1, frame=2, x0=0, y0=0, x1=1, y1=1, score=1, outside=False)
        _insert(conn, "decision", procedure_id=pid, a=t1, b=t2, action="confirm", user_id=uid, at=now, note="")
        _insert(conn, "decision", procedure_id=pid, a=t1, b=99, action="reject", user_id=uid, at=now, note="")
        _insert(conn, "job", procedure_id=pid, stage="tracking", status="failed", progress=0, message="failed",
                params="{}", attempts=2, max_attempts=2, cancel_requested=False, created_at=now,
                error='ValueError: no frames in /srv/lesionmap/data/videos/ab.mp4\nTraceback (most recent call '
                      'last):\n  File "/srv/app/workers/runner.py", line 3, in execute_job')
    engine.dispose()

    upgrade(url)
    check(url)
    engine = make_engine(url)
    with engine.begin() as conn:
        assert conn.execute(text("SELECT count(*) FROM track_frame")).scalar() == 1
        assert conn.execute(text("SELECT count(*) FROM track")).scalar() == 2
        assert len(conn.execute(text("SELECT uid FROM procedure")).scalar()) == 32
        assert conn.execute(text("SELECT error FROM job")).scalar() == "ValueError: no frames in ab.mp4"
        keys = conn.execute(text("SELECT a_key, b_key FROM decision ORDER BY id")).all()
        assert keys == [(f"{t1}:-:2-6", f"{t2}:-:2-6"), (f"{t1}:-:2-6", None)]
        conn.execute(text("DELETE FROM track WHERE id = :id"), {"id": t2})
        t3 = _insert(conn, "track", **track)
    assert t3 > t2
    assert _tables_reusing_ids(url) == []


def test_patients_upgrade_adds_its_tables_and_leaves_procedures_as_they_were(fresh_db_url):
    from sqlalchemy import text

    url = fresh_db_url
    upgrade(url, "0010_track_corrections")
    engine = make_engine(url)
    now = "2026-12-01 10:00:00.000000"
    with engine.begin() as conn:
        uid = _insert(conn, "user", email="a@b.c", full_name="", role="physician", is_active=True,
                      hashed_password="x", created_at=now)
        _insert(conn, "procedure", name="p", owner_id=uid, video_file="v.mp4", original_filename="v.mp4",
                uid="f" * 32, sha256="0" * 64, size_bytes=1, fps=25.0, frame_count=10, width=8, height=8,
                codec="h264", stride=1, status="ready", created_at=now)
        rows_before = conn.execute(text("SELECT * FROM procedure")).all()
    assert not {"patient", "patientprocedure", "crosslink", "crossdecision"} & set(inspect(engine).get_table_names())
    engine.dispose()
    upgrade(url)
    check(url)
    engine = make_engine(url)
    assert {"patient", "patientprocedure", "crosslink", "crossdecision"} <= set(inspect(engine).get_table_names())
    with engine.begin() as conn:
        assert conn.execute(text("SELECT * FROM procedure")).all() == rows_before
        assert conn.execute(text("SELECT count(*) FROM patient")).scalar() == 0
