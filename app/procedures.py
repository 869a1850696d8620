"""Registering a stored video as a procedure and starting its ingest: shared by the upload routes
and `lesionmap demo`."""

from __future__ import annotations

from sqlmodel import Session

from app.models import AuditEvent, Job, Procedure
from app.uploads import StoredVideo, safe_name
from app.workers.runner import enqueue


def register_video(session: Session, user_id: int, stored: StoredVideo, filename: str,
                   name: str | None = None) -> tuple[Procedure, Job]:
    info = stored.info
    procedure = Procedure(
        name=(name or filename).strip()[:255] or filename, owner_id=user_id, video_file=stored.relative_path,
        original_filename=safe_name(filename), sha256=stored.sha256, size_bytes=stored.size_bytes,
        fps=info.fps, frame_count=info.frame_count, width=info.width, height=info.height, codec=info.codec,
    )
    session.add(procedure)
    session.flush()
    session.add(AuditEvent(user_id=user_id, action="upload", target_type="procedure", target_id=procedure.id,
                           detail={"sha256": stored.sha256, "size": stored.size_bytes}))
    session.commit()
    job = enqueue(session, procedure.id, "ingest")
    session.refresh(procedure)
    session.refresh(job)
    return procedure, job
