"""Track corrections: keyframes (a box drawn or the shown box accepted), deleting one, ending, splitting
and joining tracks, and undo. Each is queued and applied in the order asked (202 with the correction);
`GET /procedures/{id}/corrections` is that order and what came of each."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel, Field
from sqlmodel import select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, WriterUser, get_live_or_404
from app.api.fields import DbId, FrameIndex
from app.api.responses import errors
from app.core.fields import INT64_MAX, JsonFloat, JsonInt
from app.models import Track, TrackKeyframe, User
from app.models.corrections import CorrectionPublic, KeyframePublic
from app.pipeline.tracking.correct import CorrectionRefused
from app.services import corrections

router = APIRouter(prefix="/api", tags=["corrections"])

Frame = Field(ge=0, le=INT64_MAX, description="video frame index")


class KeyframeCreate(BaseModel):
    frame: JsonInt = Frame
    box: list[JsonFloat] = Field(min_length=4, max_length=4, description="x0, y0, x1, y1 in source pixels")


class FrameBody(BaseModel):
    frame: JsonInt = Frame


class EndBody(BaseModel):
    frame: JsonInt = Frame
    direction: Literal["forward", "backward"] = Field(
        default="forward", description="forward: frames after this one are dropped; backward: frames before it")


class JoinBody(BaseModel):
    track_id: JsonInt = Field(ge=1, le=INT64_MAX, description="the other track (of the same procedure)")


def _ask(session, user: User, track_id: int, action: str, **kwargs) -> CorrectionPublic:
    track = get_live_or_404(session, Track, track_id)
    try:
        return corrections.ask(session, user, track, action, **kwargs)
    except CorrectionRefused as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from exc
    except corrections.NotAKeyframe as exc:
        raise HTTPException(status_code=404, detail=str(exc)) from exc
    except corrections.NothingToUndo as exc:
        raise HTTPException(status_code=409, detail=str(exc)) from exc


ACCEPTED = {"status_code": status.HTTP_202_ACCEPTED, "response_model": CorrectionPublic}


@router.post("/tracks/{track_id}/keyframes", **ACCEPTED)
def add_keyframe(track_id: DbId, body: KeyframeCreate, session: SessionDep, user: WriterUser) -> CorrectionPublic:
    """The physician's box on a frame of the track: a keyframe. The stretches between it and its
    neighbouring keyframes are tracked again (forward from the earlier, backward from the later)."""
    return _ask(session, user, track_id, "keyframe", frame=body.frame, box=body.box)


@router.post("/tracks/{track_id}/accept", **ACCEPTED)
def accept_keyframe(track_id: DbId, body: FrameBody, session: SessionDep, user: WriterUser) -> CorrectionPublic:
    """The box the track has on this frame, as it is, becomes a keyframe."""
    return _ask(session, user, track_id, "accept", frame=body.frame)


@router.delete("/tracks/{track_id}/keyframes/{frame}", **ACCEPTED)
def delete_keyframe(track_id: DbId, frame: FrameIndex, session: SessionDep, user: WriterUser) -> CorrectionPublic:
    """The keyframe goes; the stretch between its neighbours is tracked again."""
    return _ask(session, user, track_id, "delete_keyframe", frame=frame)


@router.post("/tracks/{track_id}/end", **ACCEPTED)
def end_track(track_id: DbId, body: EndBody, session: SessionDep, user: WriterUser) -> CorrectionPublic:
    """The track ends on this frame: the frames after it (or before it, backward) are dropped."""
    return _ask(session, user, track_id, "end", frame=body.frame, params={"direction": body.direction})


@router.post("/tracks/{track_id}/split", **ACCEPTED)
def split_track(track_id: DbId, body: FrameBody, session: SessionDep, user: WriterUser) -> CorrectionPublic:
    """Two tracks: the frames before this one, and this one on. The part with the prompt keeps the id."""
    return _ask(session, user, track_id, "split", frame=body.frame)


@router.post("/tracks/{track_id}/join", **ACCEPTED)
def join_tracks(track_id: DbId, body: JoinBody, session: SessionDep, user: WriterUser) -> CorrectionPublic:
    """One track of a fragmented appearance: the earlier track keeps its id and takes the later one's
    frames and keyframes (its prompt's box among them); the gap between them is tracked again. Not an
    identity merge: the two must not overlap in time."""
    return _ask(session, user, track_id, "join", params={"other": body.track_id})


@router.post("/tracks/{track_id}/undo", **ACCEPTED, responses=errors(409))
def undo_correction(track_id: DbId, session: SessionDep, user: WriterUser) -> CorrectionPublic:
    """Puts back what the track's latest correction replaced (its tracks keep their ids)."""
    return _ask(session, user, track_id, "undo")


@router.get("/tracks/{track_id}/keyframes", response_model=list[KeyframePublic])
def read_keyframes(track_id: DbId, session: SessionDep, user: CurrentUser) -> list[TrackKeyframe]:
    track = get_live_or_404(session, Track, track_id)
    return list(session.exec(select(TrackKeyframe).where(TrackKeyframe.track_id == track.id)
                             .order_by(TrackKeyframe.frame)).all())


@router.get("/procedures/{procedure_id}/corrections", response_model=list[CorrectionPublic])
def read_corrections(procedure: ProcedureDep, session: SessionDep) -> list[CorrectionPublic]:
    """Every correction of the procedure in the order they are applied, with what came of each."""
    return corrections.corrections_of(session, procedure.id)
