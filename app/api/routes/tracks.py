"""Lesion tracks: start tracking, list, per-frame boxes as compact arrays, masks as PNG overlays."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field
from sqlmodel import col, func, select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, SettingsDep, WriterUser, get_live_or_404
from app.api.fields import DbId, FrameIndex
from app.api.responses import errors
from app.api.schemas import TrackDetail, TrackFrames, binary
from app.core.fields import INT64_MAX, MAX_PROMPTS_PER_REQUEST, JsonInt
from app.media.thumbnails import frame_outline
from app.models import AuditEvent, Job, JobPublic, LesionPrompt, Procedure, Track, TrackFrameRow, TrackPublic
from app.pipeline.tracking.masks import mask_to_png, rle_decode
from app.workers.runner import enqueue

router = APIRouter(prefix="/api", tags=["tracks"])


class TrackingRequest(BaseModel):
    prompt_ids: list[Annotated[JsonInt, Field(ge=1, le=INT64_MAX)]] | None = Field(
        default=None, max_length=MAX_PROMPTS_PER_REQUEST, description="default: every prompt without a track")


@router.post("/procedures/{procedure_id}/tracking", response_model=JobPublic, status_code=status.HTTP_202_ACCEPTED,
             responses=errors(409))
def start_tracking(procedure: ProcedureDep, body: TrackingRequest, session: SessionDep, user: WriterUser):
    busy = session.exec(select(func.count()).select_from(Job).where(
        Job.procedure_id == procedure.id, Job.stage == "tracking", col(Job.status).in_(["queued", "running", "waiting"]))).one()
    if busy:
        raise HTTPException(status_code=409, detail="a tracking job is already queued or running")
    if body.prompt_ids:
        found = session.exec(select(func.count()).select_from(LesionPrompt).where(
            LesionPrompt.procedure_id == procedure.id, col(LesionPrompt.id).in_(body.prompt_ids))).one()
        if found != len(set(body.prompt_ids)):
            raise HTTPException(status_code=422, detail="some prompt ids are not prompts of this procedure")
    session.add(AuditEvent(user_id=user.id, action="track", target_type="procedure", target_id=procedure.id,
                           detail={"prompt_ids": body.prompt_ids}))
    job = enqueue(session, procedure.id, "tracking", {"prompt_ids": body.prompt_ids} if body.prompt_ids else {})
    session.refresh(job)
    return job


@router.get("/procedures/{procedure_id}/tracks", response_model=list[TrackPublic])
def read_tracks(procedure: ProcedureDep, session: SessionDep) -> list[Track]:
    return list(session.exec(select(Track).where(Track.procedure_id == procedure.id)
                             .order_by(Track.first_frame, Track.id)).all())


@router.get("/tracks/{track_id}", response_model=TrackDetail)
def read_track(track_id: DbId, session: SessionDep, user: CurrentUser) -> TrackDetail:
    """The track with its frames as parallel arrays: frame[i], box[i] (source px), score[i], outside[i]."""
    track = get_live_or_404(session, Track, track_id)
    rows = session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == track.id)
                        .order_by(TrackFrameRow.frame)).all()
    frames = TrackFrames(frame=[r.frame for r in rows],
                         box=[[round(r.x0, 2), round(r.y0, 2), round(r.x1, 2), round(r.y1, 2)] for r in rows],
                         score=[round(r.score, 4) for r in rows], outside=[r.outside for r in rows],
                         has_mask=[r.mask_rle is not None for r in rows])
    return TrackDetail.model_validate(track, update={"frames": frames})


@router.get("/tracks/{track_id}/masks/{frame}.png", response_class=Response,
            responses=binary("image/png", "the mask as an RGBA overlay"))
def read_mask(track_id: DbId, frame: FrameIndex, session: SessionDep, user: CurrentUser,
              size: str = Query("work", pattern="^(work|source)$")) -> Response:
    """The mask of one frame as an RGBA overlay (filled, with an outline)."""
    track = get_live_or_404(session, Track, track_id)
    row = session.get(TrackFrameRow, (track.id, frame))
    if row is None or row.mask_rle is None:
        raise HTTPException(status_code=404, detail=f"track {track_id} has no mask at frame {frame}")
    target = (track.source_width, track.source_height) if size == "source" else None
    return Response(mask_to_png(rle_decode(row.mask_rle), target), media_type="image/png",
                    headers={"Cache-Control": "no-store"})


@router.get("/tracks/{track_id}/outline/{frame}.jpg", response_class=Response,
            responses=binary("image/jpeg", "the frame around the box, with the mask outline"))
async def read_outline(track_id: DbId, frame: FrameIndex, session: SessionDep, settings: SettingsDep,
                       user: CurrentUser) -> Response:
    """The frame around the track's box with its mask outline (review evidence, record thumbnails)."""
    track = get_live_or_404(session, Track, track_id)
    row = session.get(TrackFrameRow, (track.id, frame))
    if row is None or row.outside:
        raise HTTPException(status_code=404, detail=f"track {track_id} is not visible at frame {frame}")
    video = settings.data_dir / session.get(Procedure, track.procedure_id).video_file
    data = await run_in_threadpool(frame_outline, video, frame, (row.x0, row.y0, row.x1, row.y1), row.mask_rle)
    return Response(data, media_type="image/jpeg", headers={"Cache-Control": "no-store"})
