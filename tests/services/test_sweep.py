"""app/services/sweep.py and `lesionmap sweep`: what no row owns is reported, then removed; what a live
procedure holds, and anything younger than the grace period, is kept."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from sqlmodel import select

from app.core.config import get_settings
from app.core.db import session_scope
from app.models import Procedure, User, utcnow
from app.services.sweep import ORPHAN_GRACE_S, find_orphans, remove, report
from tests.utils.users import new_user

OLD = time.time() - ORPHAN_GRACE_S - 60
EXPIRED = time.time() - get_settings().upload_expiry_hours * 3600 - 60


def _procedure(session, owner_id: int, video: str, deleted: bool = False) -> Procedure:
    row = Procedure(name="p", owner_id=owner_id, video_file=video, sha256="2" * 64, size_bytes=1, fps=25,
                    frame_count=9, width=64, height=48, deleted_at=utcnow() if deleted else None)
    session.add(row)
    session.flush()
    return row


def _old(path):
    os.utime(path, (OLD, OLD))


def _layout(tmp_path):
    """A data directory with one of each kind of file, its rows in the test database."""
    with session_scope() as session:
        owner = session.exec(select(User).where(User.email == new_user())).one().id
        held = _procedure(session, owner, "videos/held-by-a-live-procedure.mp4")
        gone = _procedure(session, owner, "videos/of-a-deleted-one.mp4", deleted=True)
        uids = held.uid, gone.uid
    files = {}
    for name in ("held-by-a-live-procedure.mp4", "of-a-deleted-one.mp4", "young.mp4"):
        files[name] = tmp_path / "videos" / name
        files[name].parent.mkdir(parents=True, exist_ok=True)
        files[name].write_bytes(b"v" * 1000)
    for name in ("held-by-a-live-procedure.mp4", "of-a-deleted-one.mp4"):
        _old(files[name])
    for uid in (*uids, "never-a-procedure"):
        (tmp_path / "artifacts" / uid / "topology").mkdir(parents=True)
        (tmp_path / "artifacts" / uid / "topology" / "topology.json").write_text("{}")
        _old(tmp_path / "artifacts" / uid)
    (tmp_path / "uploads").mkdir()
    stale = tmp_path / "uploads" / ("a" * 24)
    for suffix in (".part", ".json"):
        stale.with_suffix(suffix).write_bytes(b"p" * 10)
        os.utime(stale.with_suffix(suffix), (EXPIRED, EXPIRED))
    (tmp_path / "uploads" / ("b" * 24 + ".part")).write_bytes(b"fresh")
    return uids


def test_orphans_are_reported_then_removed_and_owned_files_kept(tmp_path):
    settings = get_settings().model_copy(update={"data_dir": tmp_path})
    live_uid, deleted_uid = _layout(tmp_path)
    with session_scope(write=False) as session:
        found = find_orphans(session, settings)
    named = {o.path.relative_to(tmp_path).as_posix(): o.why for o in found}
    assert named == {
        "videos/of-a-deleted-one.mp4": "a video no procedure holds",
        f"artifacts/{deleted_uid}": "artifacts of a deleted procedure",
        "artifacts/never-a-procedure": "artifacts of no procedure",
        f"uploads/{'a' * 24}.part": "an upload untouched for over 24 h",
        f"uploads/{'a' * 24}.json": "an upload untouched for over 24 h",
    }
    lines = report(found, tmp_path, removed=False)
    assert lines[-1] == "would remove 5 orphaned file(s) and folder(s), 0.0 MB"
    assert all(p.exists() for p in (o.path for o in found))  # finding removes nothing

    assert remove(found) == found
    assert not any(o.path.exists() for o in found)
    for kept in ("videos/held-by-a-live-procedure.mp4", "videos/young.mp4", f"artifacts/{live_uid}/topology",
                 f"uploads/{'b' * 24}.part"):
        assert (tmp_path / kept).exists(), kept


def test_an_orphan_that_changed_since_it_was_found_is_kept(tmp_path):
    settings = get_settings().model_copy(update={"data_dir": tmp_path})
    _layout(tmp_path)
    with session_scope(write=False) as session:
        found = find_orphans(session, settings)
    video = tmp_path / "videos" / "of-a-deleted-one.mp4"
    os.utime(video)  # an upload of the same bytes placed it again meanwhile
    assert video not in {o.path for o in remove(found)} and video.exists()


def test_the_cli_dry_run_reports_and_the_sweep_removes(tmp_path):
    data = tmp_path / "data"
    env = {k: v for k, v in os.environ.items() if not k.startswith("LESIONMAP_")}
    env.update(LESIONMAP_DATA_DIR=str(data), LESIONMAP_QUEUE_BACKEND="sqlite")
    orphan = data / "videos" / ("c" * 64 + ".mp4")
    orphan.parent.mkdir(parents=True)
    orphan.write_bytes(b"x" * 2_000_000)
    _old(orphan)

    def cli(*args: str) -> str:
        done = subprocess.run([sys.executable, "-m", "app.cli", "sweep", *args], env=env, capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        return done.stdout

    assert cli("--dry-run").splitlines() == [f"videos/{orphan.name}: a video no procedure holds (2.0 MB)",
                                              "would remove 1 orphaned file(s) and folder(s), 2.0 MB"]
    assert orphan.exists()
    assert cli().splitlines()[-1] == "removed 1 orphaned file(s) and folder(s), 2.0 MB"
    assert not orphan.exists()
    assert cli().splitlines() == ["removed 0 orphaned file(s) and folder(s), 0.0 MB"]
