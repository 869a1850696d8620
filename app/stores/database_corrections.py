"""The correction queue and editable tracks in the database (DatabaseStore's part for the
`tracking.correct` stage). A correction's write replaces the tracks it names in one transaction and
keeps what they were (`TrackCorrection.before`), which its undo puts back; the track keeps its id."""

from __future__ import annotations

import json
from datetime import datetime
from typing import Any

import zstandard
from sqlmodel import Session, col, delete, select

from app.core.db import session_scope
from app.core.fields import utc_iso
from app.models import (
    Job,
    LesionPrompt,
    Procedure,
    Track,
    TrackCorrection,
    TrackFrameRow,
    TrackKeyframe,
    User,
    utcnow,
)
from app.pipeline.linking import frame_nodes_of, node_context
from app.pipeline.tracking import Track as PipelineTrack
from app.pipeline.tracking import TrackFrame
from app.pipeline.tracking.correct import CorrectionRefused
from app.pipeline.tracking.prompts import Prompt
from app.stores.corrections import CorrectionOutcome, CorrectionTask, EditableTrack, StoredKeyframe

LIVE_JOB = ("queued", "running", "waiting")


def _task(row: TrackCorrection) -> CorrectionTask:
    return CorrectionTask(row.id, row.action, row.track_id, row.frame, None if row.box is None else tuple(row.box),
                          dict(row.params), row.user_id)


def _dump(row: Any) -> dict[str, Any]:
    return {k: (v.isoformat() if isinstance(v, datetime) else v) for k, v in row.model_dump().items()}


def _load(model: type, data: dict[str, Any]) -> Any:
    fields = {k: (datetime.fromisoformat(v) if k in ("created_at", "corrected_at") and v else v)
              for k, v in data.items()}
    return model(**fields)


class CorrectionRows:
    """Mixed into DatabaseStore: it gives procedure_id, settings and _topology_now."""

    procedure_id: int

    def claim_correction(self, job_id: int) -> CorrectionTask | None:
        with session_scope() as session:
            # One correction of a procedure at a time, in request order; the lock orders the claims of
            # workers on PostgreSQL (a SQLite write transaction holds the database already).
            session.exec(select(Procedure.id).where(Procedure.id == self.procedure_id).with_for_update()).first()
            running = session.exec(select(TrackCorrection).where(
                TrackCorrection.procedure_id == self.procedure_id, TrackCorrection.status == "running")).first()
            if running is not None:
                owner = session.get(Job, running.job_id) if running.job_id else None
                if running.job_id == job_id or owner is None or owner.status not in LIVE_JOB:
                    running.job_id = job_id  # this job's own (it was re-run), or one a dead job left
                    session.add(running)
                    return _task(running)
                return None
            row = session.exec(select(TrackCorrection).where(
                TrackCorrection.procedure_id == self.procedure_id, TrackCorrection.status == "pending")
                .order_by(TrackCorrection.id)).first()
            if row is None:
                return None
            row.status, row.job_id = "running", job_id
            session.add(row)
            return _task(row)

    def video_frame_count(self) -> int:
        return self._procedure().frame_count

    def editable_track(self, track_id: int) -> EditableTrack | None:
        with session_scope(write=False) as session:
            row = session.get(Track, track_id)
            if row is None or row.procedure_id != self.procedure_id:
                return None
            return _editable(session, row)

    def apply_correction(self, task: CorrectionTask, outcome: CorrectionOutcome) -> list[int]:
        with session_scope() as session:
            ids = [t.id for t in outcome.tracks if t.id is not None] + list(outcome.removed)
            before = {"tracks": [_snapshot(session, i) for i in ids]}
            frame_nodes = frame_nodes_of(self._topology_now())
            for track_id in outcome.removed:
                _remove(session, track_id)
            left = [_write(session, self.procedure_id, et, frame_nodes, task) for et in outcome.tracks]
            before["created"] = [i for i in left if i not in ids]
            row = session.get(TrackCorrection, task.id)
            row.status, row.tracks, row.finished_at = "done", left, utcnow()
            row.message = outcome.message
            row.before = zstandard.ZstdCompressor(level=3).compress(json.dumps(before).encode())
            session.add(row)
        return left

    def undo_correction(self, task: CorrectionTask) -> list[int]:
        with session_scope() as session:
            target = _undo_target(session, self.procedure_id, task.track_id)
            before = json.loads(zstandard.ZstdDecompressor().decompress(target.before))
            for track_id in before["created"]:
                _remove(session, track_id)
            restored = []
            for snap in before["tracks"]:
                _remove(session, snap["track"]["id"])
                session.flush()
                if snap["prompt"] is not None and session.get(LesionPrompt, snap["prompt"]["id"]) is None:
                    session.add(_load(LesionPrompt, snap["prompt"]))
                    session.flush()
                session.add(_load(Track, snap["track"]))
                session.flush()
                session.bulk_insert_mappings(TrackFrameRow, snap["frames"])
                session.bulk_insert_mappings(TrackKeyframe, [
                    {**k, "created_at": datetime.fromisoformat(k["created_at"])} for k in snap["keyframes"]])
                restored.append(snap["track"]["id"])
            target.undone_by = task.id
            row = session.get(TrackCorrection, task.id)
            row.status, row.tracks, row.finished_at = "done", restored, utcnow()
            row.message = f"undid correction {target.id} ({target.action})"
            row.params = {**row.params, "of": target.id}
            session.add_all([target, row])
        return restored

    def fail_correction(self, task: CorrectionTask, message: str) -> None:
        with session_scope() as session:
            row = session.get(TrackCorrection, task.id)
            row.status, row.message, row.finished_at = "failed", message[:500], utcnow()
            session.add(row)

    def fail_running_corrections(self, job_id: int, message: str) -> None:
        with session_scope() as session:
            for row in session.exec(select(TrackCorrection).where(TrackCorrection.job_id == job_id,
                                                                  TrackCorrection.status == "running")).all():
                row.status, row.message, row.finished_at = "failed", message[:500], utcnow()
                session.add(row)

    def corrected_track_ids(self, job_id: int) -> list[int]:
        with session_scope(write=False) as session:
            rows = session.exec(select(TrackCorrection.tracks).where(TrackCorrection.job_id == job_id,
                                                                     TrackCorrection.status == "done")).all()
            ids = {i for tracks in rows for i in tracks}
            live = session.exec(select(Track.id).where(col(Track.id).in_(ids))).all() if ids else []
        return sorted(live)


def keyframes_of(session: Session, track_id: int) -> list[dict[str, Any]]:
    """The track's keyframes as the record gives them: frame, box, kind, author (email) and time."""
    rows = session.exec(select(TrackKeyframe, User.email).outerjoin(User, User.id == TrackKeyframe.created_by)
                        .where(TrackKeyframe.track_id == track_id).order_by(TrackKeyframe.frame)).all()
    return [{"frame": k.frame, "box": [k.x0, k.y0, k.x1, k.y1], "kind": k.kind, "author": email,
             "time": utc_iso(k.created_at)} for k, email in rows]


def undoable(session: Session, procedure_id: int, track_id: int) -> TrackCorrection | None:
    """The latest applied correction that left or replaced this track, if nothing later touched its tracks."""
    done = session.exec(select(TrackCorrection).where(
        TrackCorrection.procedure_id == procedure_id, TrackCorrection.status == "done",
        TrackCorrection.action != "undo", col(TrackCorrection.undone_by).is_(None))
        .order_by(col(TrackCorrection.id).desc())).all()
    target = next((c for c in done if track_id in c.tracks or c.track_id == track_id), None)
    if target is None:
        return None
    touched = set(target.tracks) | {target.track_id}
    later = session.exec(select(TrackCorrection).where(
        TrackCorrection.procedure_id == procedure_id, TrackCorrection.status == "done",
        TrackCorrection.id > target.id)).all()
    return None if any(touched & (set(c.tracks) | {c.track_id}) for c in later if c.action != "undo") else target


def _undo_target(session: Session, procedure_id: int, track_id: int) -> TrackCorrection:
    target = undoable(session, procedure_id, track_id)
    if target is None:
        raise CorrectionRefused(f"track {track_id} has no correction to undo (or a later correction of its tracks "
                                "must be undone first)")
    return target


def _editable(session: Session, row: Track) -> EditableTrack:
    frames = session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == row.id)
                          .order_by(TrackFrameRow.frame)).all()
    keys = session.exec(select(TrackKeyframe).where(TrackKeyframe.track_id == row.id)
                        .order_by(TrackKeyframe.frame)).all()
    prompt_row = session.get(LesionPrompt, row.prompt_id) if row.prompt_id else None
    tracked = [f for f in frames if not f.outside]
    if prompt_row is not None:
        prompt = Prompt(frame=prompt_row.frame, box=(prompt_row.x0, prompt_row.y0, prompt_row.x1, prompt_row.y1),
                        label=prompt_row.label, source=prompt_row.source)
    else:  # a split's part: no prompt of its own (its keyframes anchor it)
        anchor = tracked[0] if tracked else frames[0]
        prompt = Prompt(frame=anchor.frame, box=(anchor.x0, anchor.y0, anchor.x1, anchor.y1), source="split")
    track = PipelineTrack(
        prompt=prompt, first=row.first_frame, representative=row.representative_frame, last=row.last_frame,
        frames=[TrackFrame(f.frame, (f.x0, f.y0, f.x1, f.y1), f.score, f.outside, f.mask_rle, f.origin)
                for f in frames],
        quality=dict(row.quality), engine={"name": row.engine_name, "version": row.engine_version},
        stride=row.stride, source_size=(row.source_width, row.source_height),
        work_size=(row.work_width, row.work_height), ended=dict(row.ended), nodes=row.nodes)
    return EditableTrack(row.id, row.prompt_id, track,
                         [StoredKeyframe(k.frame, (k.x0, k.y0, k.x1, k.y1), k.kind, k.created_by, k.created_at)
                          for k in keys])


def _snapshot(session: Session, track_id: int) -> dict[str, Any]:
    row = session.get(Track, track_id)
    prompt = session.get(LesionPrompt, row.prompt_id) if row.prompt_id else None
    frames = session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == track_id)).all()
    keys = session.exec(select(TrackKeyframe).where(TrackKeyframe.track_id == track_id)).all()
    return {"track": _dump(row), "prompt": None if prompt is None else _dump(prompt),
            "frames": [f.model_dump() for f in frames], "keyframes": [_dump(k) for k in keys]}


def _remove(session: Session, track_id: int) -> None:
    """The track and what hangs off it; a joined track's prompt with it (its box is a keyframe now)."""
    row = session.get(Track, track_id)
    if row is None:
        return
    prompt = session.get(LesionPrompt, row.prompt_id) if row.prompt_id else None
    session.delete(prompt if prompt is not None else row)  # a prompt's delete cascades to its track
    session.flush()
    session.expunge(row) if row in session else None


def _write(session: Session, procedure_id: int, et: EditableTrack, frame_nodes: Any, task: CorrectionTask) -> int:
    t = et.track
    visible = [f.frame for f in t.frames if not f.outside]
    if et.id is None:
        row = Track(procedure_id=procedure_id, prompt_id=None, job_id=None, source_width=t.source_size[0],
                    source_height=t.source_size[1], work_width=t.work_size[0], work_height=t.work_size[1],
                    engine_name=str(t.engine.get("name", "")), engine_version=str(t.engine.get("version", "")))
    else:
        row = session.get(Track, et.id)
        session.exec(delete(TrackFrameRow).where(TrackFrameRow.track_id == et.id))
        session.exec(delete(TrackKeyframe).where(TrackKeyframe.track_id == et.id))
    row.first_frame, row.representative_frame, row.last_frame = t.first, t.representative, t.last
    row.tracked_frames, row.quality, row.ended = len(visible), t.quality, t.ended
    row.nodes = node_context(frame_nodes, visible)
    row.corrections, row.corrected_at = row.corrections + 1, utcnow()
    session.add(row)
    session.flush()
    session.bulk_insert_mappings(TrackFrameRow, [
        {"track_id": row.id, "frame": f.frame, "x0": f.box[0], "y0": f.box[1], "x1": f.box[2], "y1": f.box[3],
         "score": f.score, "outside": f.outside, "mask_rle": f.mask_rle, "origin": f.origin} for f in t.frames])
    session.bulk_insert_mappings(TrackKeyframe, [
        {"track_id": row.id, "frame": k.frame, "x0": k.box[0], "y0": k.box[1], "x1": k.box[2], "y1": k.box[3],
         "kind": k.kind, "created_by": k.user_id, "created_at": k.at or utcnow()} for k in et.keyframes])
    return row.id
