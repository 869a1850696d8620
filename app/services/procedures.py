"""A procedure's life: registering a stored video and starting its ingest (the upload routes and
`lesionmap demo`), where its files live, and deleting it.

Files are keyed by the procedure's `uid`, never by its row id, so nothing a deleted procedure left on
disk can ever be served as another's. Deleting keeps the row as a tombstone and the physicians'
decision log as an archive; the video, artifacts and derived layers go."""

from __future__ import annotations

import shutil

from sqlalchemy import delete as sql_delete
from sqlmodel import Session, SQLModel, col, func, select

from app.core.config import Settings
from app.models import AuditEvent, Job, JobStatus, LocalCloudRow, Procedure, User, utcnow
from app.services.artifacts import artifacts_of
from app.services.uploads import StoredVideo, place, safe_name
from app.workers.runner import enqueue, request_cancel

# Kept when a procedure is deleted: the tombstone, the decision log (an archive of what physicians
# decided), and the jobs (a running one must still find its row to stop).
_KEPT_ON_DELETE = {"procedure", "decision", "job"}


def register_video(session: Session, settings: Settings, user_id: int, stored: StoredVideo, filename: str,
                   name: str | None = None) -> tuple[Procedure, Job]:
    """The procedure row first, then the video into place, then the commit: a row the database refuses
    fails before the file moves (the staged file is dropped), and a commit that fails after the move
    takes the file back unless another procedure holds the same bytes. No video is left unowned."""
    info = stored.info
    try:
        procedure = Procedure(
            name=(name or filename).strip()[:255] or filename, owner_id=user_id, video_file=stored.relative_path,
            original_filename=safe_name(filename), sha256=stored.sha256, size_bytes=stored.size_bytes,
            fps=info.fps, frame_count=info.frame_count, width=info.width, height=info.height, codec=info.codec,
        )
        session.add(procedure)
        session.flush()
        session.add(AuditEvent(user_id=user_id, action="upload", target_type="procedure", target_id=procedure.id,
                               detail={"sha256": stored.sha256, "size": stored.size_bytes}))
        session.flush()
    except BaseException:
        session.rollback()
        stored.staged.unlink(missing_ok=True)
        raise
    final = place(settings, stored)
    try:
        session.commit()
    except BaseException:
        session.rollback()
        if not _holders(session, stored.relative_path):
            final.unlink(missing_ok=True)
        raise
    job = enqueue(session, procedure.id, "ingest")
    session.refresh(procedure)
    session.refresh(job)
    return procedure, job


def _holders(session: Session, video_file: str) -> int:
    """Live procedures whose video is this file (videos are stored once per content)."""
    return session.exec(live(select(func.count()).select_from(Procedure)).where(Procedure.video_file == video_file)).one()


def live(query):  # noqa: ANN001, ANN201 - a select() over Procedure
    """`query` restricted to procedures that are not deleted."""
    return query.where(col(Procedure.deleted_at).is_(None))


def may_delete(user: User, procedure: Procedure) -> bool:
    return user.role == "admin" or procedure.owner_id == user.id


def delete_procedure(session: Session, settings: Settings, procedure: Procedure, user: User) -> None:
    """Soft delete: cancel its jobs, drop its derived rows and files, keep the tombstone and decisions."""
    for job in session.exec(select(Job).where(Job.procedure_id == procedure.id,
                                              col(Job.status).in_([JobStatus.queued, JobStatus.running, JobStatus.waiting]))).all():
        request_cancel(session, job)
    procedure.deleted_at, procedure.deleted_by = utcnow(), user.id
    session.add(procedure)
    for table in reversed(SQLModel.metadata.sorted_tables):
        if "procedure_id" in table.c and table.name not in _KEPT_ON_DELETE:
            session.exec(sql_delete(table).where(table.c.procedure_id == procedure.id))
    session.add(AuditEvent(user_id=user.id, action="delete", target_type="procedure", target_id=procedure.id,
                           detail={"sha256": procedure.sha256, "owner_id": procedure.owner_id}))
    session.commit()
    shutil.rmtree(artifacts_of(settings, procedure), ignore_errors=True)
    if not _holders(session, procedure.video_file):  # another live procedure may hold the same file
        (settings.data_dir / procedure.video_file).unlink(missing_ok=True)


def adopt_legacy_artifacts(session: Session, settings: Settings) -> int:
    """Artifact folders named by row id (before 0006) move to the uid; their frame cache is dropped,
    since a cache written under a reused id may hold another procedure's frames. Returns folders moved."""
    moved = 0
    for procedure in session.exec(select(Procedure)).all():
        old = settings.artifacts_dir / str(procedure.id)
        if not old.is_dir():
            continue
        new = artifacts_of(settings, procedure)
        shutil.rmtree(old / "frames", ignore_errors=True)
        if procedure.deleted_at is None and not new.exists():
            old.rename(new)
            moved += 1
        else:
            shutil.rmtree(old, ignore_errors=True)
    if moved:
        _rebase_cloud_paths(session, settings)
    session.commit()
    return moved


def _rebase_cloud_paths(session: Session, settings: Settings) -> None:
    """Cloud file paths are stored relative to the data dir, through the old folder name."""
    prefix = settings.artifacts_dir.relative_to(settings.data_dir).as_posix()
    uid_of = dict(session.exec(select(Procedure.id, Procedure.uid)).all())
    for row in session.exec(select(LocalCloudRow)).all():
        old, new = f"{prefix}/{row.procedure_id}/", f"{prefix}/{uid_of[row.procedure_id]}/"
        row.ply_file = row.ply_file.replace(old, new, 1) if row.ply_file.startswith(old) else row.ply_file
        row.viser_file = row.viser_file.replace(old, new, 1) if row.viser_file.startswith(old) else row.viser_file
        session.add(row)
