"""Asking for a track correction: checked against the track as it stands, recorded with its audit
event, queued behind the procedure's earlier corrections, and a `tracking.correct` job to apply it.
The stage checks it again when its turn comes (an earlier correction may have changed the track)."""

from __future__ import annotations

from typing import Any

from sqlmodel import Session, select

from app.models import AuditEvent, Job, Procedure, Track, TrackCorrection, TrackFrameRow, TrackKeyframe, User
from app.models.corrections import CorrectionPublic
from app.pipeline.tracking.correct import CorrectionRefused, check_frame, check_split
from app.pipeline.tracking.prompts import make_prompt
from app.stores.database_corrections import undoable
from app.workers.runner import enqueue

STAGE = "tracking.correct"


class NothingToUndo(LookupError):
    pass


class NotAKeyframe(LookupError):
    pass


def _rows(session: Session, track: Track) -> list[tuple[int, bool]]:
    return [(f, o) for f, o in session.exec(select(TrackFrameRow.frame, TrackFrameRow.outside)
                                            .where(TrackFrameRow.track_id == track.id).order_by(TrackFrameRow.frame))]


def _pending(session: Session, procedure_id: int) -> bool:
    return session.exec(select(TrackCorrection.id).where(
        TrackCorrection.procedure_id == procedure_id,
        TrackCorrection.status.in_(["pending", "running"]))).first() is not None


def check(session: Session, procedure: Procedure, track: Track, action: str, frame: int | None,
          box: list[float] | None, params: dict[str, Any]) -> None:
    """Refuses (CorrectionRefused, NotAKeyframe, NothingToUndo) what cannot apply to the track now."""
    rows = _rows(session, track)
    if action in ("keyframe", "accept", "end", "split"):
        check_frame(track.id, rows, track.stride, frame, procedure.frame_count, tracked=action != "keyframe")
    if action == "keyframe":
        try:
            make_prompt(frame, box, width=procedure.width, height=procedure.height, frame_count=procedure.frame_count)
        except ValueError as exc:
            raise CorrectionRefused(str(exc)) from exc
    elif action == "split":
        check_split(track.id, rows, frame)
    elif action == "delete_keyframe":
        if session.exec(select(TrackKeyframe.id).where(TrackKeyframe.track_id == track.id,
                                                       TrackKeyframe.frame == frame)).first() is None:
            raise NotAKeyframe(f"frame {frame} is not a keyframe of track {track.id}")
    elif action == "join":
        _check_join(session, track, params["other"])
    elif action == "undo" and not _pending(session, procedure.id) and undoable(session, procedure.id, track.id) is None:
        raise NothingToUndo(f"track {track.id} has no correction to undo (or a later correction of its tracks must "
                            "be undone first)")


def _check_join(session: Session, track: Track, other_id: int) -> None:
    other = session.get(Track, other_id)
    if other is None:
        raise CorrectionRefused(f"track {other_id} does not exist")
    if other.procedure_id != track.procedure_id:
        raise CorrectionRefused(f"track {other_id} belongs to another procedure: only tracks of one procedure join")
    if other.id == track.id:
        raise CorrectionRefused("a track cannot be joined with itself")
    a, b = sorted([track, other], key=lambda t: t.first_frame if t.first_frame is not None else -1)
    if a.stride != b.stride or a.first_frame is None or b.first_frame is None:
        raise CorrectionRefused("only tracks with tracked frames on one frame grid join")
    if b.first_frame <= a.last_frame:
        raise CorrectionRefused(f"tracks {a.id} and {b.id} overlap (frames {b.first_frame}-"
                                f"{min(a.last_frame, b.last_frame)}): one appearance cannot be tracked twice in the "
                                "same frames")


def ask(session: Session, user: User, track: Track, action: str, frame: int | None = None,
        box: list[float] | None = None, params: dict[str, Any] | None = None) -> CorrectionPublic:
    params = params or {}
    procedure = session.get(Procedure, track.procedure_id)
    check(session, procedure, track, action, frame, box, params)
    row = TrackCorrection(procedure_id=procedure.id, track_id=track.id, action=action, frame=frame,
                          box=None if box is None else [float(v) for v in box], params=params, user_id=user.id)
    session.add(row)
    session.flush()
    correction_id = row.id
    session.add(AuditEvent(user_id=user.id, action="track_correct", target_type="track", target_id=track.id,
                           detail={"correction": correction_id, "action": action, "frame": frame, "box": row.box,
                                   **params}))
    session.commit()
    # A queued job takes every correction waiting when it starts; one running may have looked already.
    queued = session.exec(select(Job.id).where(Job.procedure_id == procedure.id, Job.stage == STAGE,
                                               Job.status == "queued")).first()
    if queued is None:
        enqueue(session, procedure.id, STAGE, {})
    return public(session, session.get(TrackCorrection, correction_id))


def public(session: Session, row: TrackCorrection) -> CorrectionPublic:
    session.refresh(row)
    email = session.get(User, row.user_id).email
    return CorrectionPublic.model_validate(row, update={"user": email})


def corrections_of(session: Session, procedure_id: int) -> list[CorrectionPublic]:
    rows = session.exec(select(TrackCorrection, User.email).join(User, User.id == TrackCorrection.user_id)
                        .where(TrackCorrection.procedure_id == procedure_id).order_by(TrackCorrection.id)).all()
    return [CorrectionPublic.model_validate(r, update={"user": email}) for r, email in rows]
