"""Files under the data directory that no row owns, reported and removed: videos no live procedure
holds, artifact folders of procedures that are deleted or never existed, and unfinished uploads past
their expiry. `lesionmap sweep` runs it (`--dry-run` only reports), and so does `lesionmap serve` at start.

Nothing younger than ORPHAN_GRACE_S is touched: a video is placed a moment before its row commits (and
its time set then), and a folder is made just after; from another process the row is not yet visible."""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from sqlmodel import Session, select

from app.core.config import Settings
from app.models import Procedure
from app.services.uploads import ResumableUploads

ORPHAN_GRACE_S = 3600


@dataclass(frozen=True)
class Orphan:
    path: Path
    why: str
    size_bytes: int


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _old(path: Path, cutoff: float) -> bool:
    try:
        return path.stat().st_mtime < cutoff
    except FileNotFoundError:  # gone meanwhile
        return False


def find_orphans(session: Session, settings: Settings) -> list[Orphan]:
    cutoff = time.time() - ORPHAN_GRACE_S
    rows = session.exec(select(Procedure.uid, Procedure.video_file, Procedure.deleted_at)).all()
    held = {settings.data_dir / video for _, video, deleted in rows if deleted is None}
    live_uids = {uid for uid, _, deleted in rows if deleted is None}
    deleted_uids = {uid for uid, _, deleted in rows if deleted is not None}
    found = []
    if settings.videos_dir.is_dir():
        found += [Orphan(p, "a video no procedure holds", _size(p)) for p in sorted(settings.videos_dir.iterdir())
                  if p.is_file() and p not in held and _old(p, cutoff)]
    if settings.artifacts_dir.is_dir():
        found += [Orphan(p, "artifacts of a deleted procedure" if p.name in deleted_uids else
                         "artifacts of no procedure", _size(p))
                  for p in sorted(settings.artifacts_dir.iterdir())
                  if p.is_dir() and p.name not in live_uids and _old(p, cutoff)]
    uploads = ResumableUploads(settings)
    found += [Orphan(p, f"an upload untouched for over {settings.upload_expiry_hours:g} h", _size(p))
              for stem in sorted(uploads.expired()) for p in uploads.files_of(stem)]
    return found


def remove(orphans: list[Orphan]) -> list[Orphan]:
    """Delete them; returns those deleted. One that changed since it was found (an upload placed the
    same video again, a chunk arrived) is kept."""
    cutoff = time.time() - ORPHAN_GRACE_S
    gone = []
    for orphan in orphans:
        if _old(orphan.path, cutoff):
            if orphan.path.is_dir():
                shutil.rmtree(orphan.path, ignore_errors=True)
            else:
                orphan.path.unlink(missing_ok=True)
            gone.append(orphan)
    return gone


def report(orphans: list[Orphan], data_dir: Path, removed: bool) -> list[str]:
    lines = [f"{o.path.relative_to(data_dir).as_posix()}: {o.why} ({o.size_bytes / 1e6:.1f} MB)" for o in orphans]
    total = sum(o.size_bytes for o in orphans) / 1e6
    verb = "removed" if removed else "would remove"
    return lines + [f"{verb} {len(orphans)} orphaned file(s) and folder(s), {total:.1f} MB"]
