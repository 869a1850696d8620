"""Sighting proposals: where else the system found a tracked lesion. Listed per procedure; a physician
accepts one (a new prompt, tracked at once) or dismisses it (never proposed again); the search can be
asked for again. Accepting twice gives the one prompt the first accept made."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field
from sqlmodel import func, select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, SettingsDep, WriterUser, get_live_or_404
from app.api.fields import DbId
from app.api.responses import errors
from app.api.schemas import binary
from app.media.thumbnails import frame_outline
from app.models import AuditEvent, Job, JobPublic, Procedure, ProposalPublic, Role, SightingProposal, User
from app.services import proposals as sightings
from app.stages.base import MAX_IDS, RowId
from app.workers import runner

router = APIRouter(prefix="/api", tags=["proposals"])


def get_physician(user: WriterUser) -> User:
    if user.role != Role.physician:
        raise HTTPException(status_code=403, detail="only a physician accepts or dismisses a proposal")
    return user


PhysicianUser = Annotated[User, Depends(get_physician)]


class AcceptResult(BaseModel):
    proposal: ProposalPublic
    prompt_id: int = Field(description="the prompt the accept made (the same one on every accept)")
    job_id: int | None = Field(description="the tracking run of that prompt; null when it was accepted before")


class SearchRequest(BaseModel):
    track_ids: list[RowId] | None = Field(default=None, max_length=MAX_IDS,
                                          description="the tracks to search for; none: every track")


@router.get("/procedures/{procedure_id}/proposals", response_model=list[ProposalPublic])
def read_proposals(procedure: ProcedureDep, session: SessionDep,
                   status: Literal["pending", "accepted", "dismissed"] | None = Query(default=None)
                   ) -> list[ProposalPublic]:
    """Best first per source prompt (`rank`); each with its frame, box and score components."""
    return sightings.listed(session, procedure.id, status)


def _conflict(exc: sightings.ProposalConflict) -> HTTPException:
    return HTTPException(status_code=409, detail=str(exc))


@router.post("/proposals/{proposal_id}/accept", response_model=AcceptResult, responses=errors(409))
def accept_proposal(proposal_id: DbId, session: SessionDep, user: PhysicianUser) -> AcceptResult:
    row = get_live_or_404(session, SightingProposal, proposal_id)
    try:
        done = sightings.accept(session, row, user)
    except sightings.ProposalConflict as exc:
        raise _conflict(exc) from exc
    return AcceptResult(proposal=sightings.public(session, [done.proposal])[0], prompt_id=done.prompt.id,
                        job_id=None if done.job is None else done.job.id)


@router.post("/proposals/{proposal_id}/dismiss", response_model=ProposalPublic, responses=errors(409))
def dismiss_proposal(proposal_id: DbId, session: SessionDep, user: PhysicianUser) -> ProposalPublic:
    row = get_live_or_404(session, SightingProposal, proposal_id)
    try:
        row = sightings.dismiss(session, row, user)
    except sightings.ProposalConflict as exc:
        raise _conflict(exc) from exc
    return sightings.public(session, [row])[0]


@router.post("/procedures/{procedure_id}/proposals/search", response_model=JobPublic,
             status_code=status.HTTP_201_CREATED, responses=errors(409))
def request_search(procedure: ProcedureDep, body: SearchRequest, session: SessionDep, user: WriterUser) -> Job:
    """Runs the search again (it also runs on its own after each tracking run); its progress is the job's."""
    running = session.exec(select(func.count()).select_from(Job).where(
        Job.procedure_id == procedure.id, Job.stage == "proposals",
        Job.status.in_(["queued", "running", "waiting"]))).one()
    if running:
        raise HTTPException(status_code=409, detail="a proposals search is already queued or running")
    params = body.model_dump(exclude_none=True)
    session.add(AuditEvent(user_id=user.id, action="enqueue", target_type="procedure", target_id=procedure.id,
                           detail={"stage": "proposals", "params": params}))
    job = runner.enqueue(session, procedure.id, "proposals", params)
    session.refresh(job)
    return job


@router.get("/proposals/{proposal_id}/thumbnail.jpg", response_class=Response,
            responses=binary("image/jpeg", "the frame around the proposed box, with the box drawn"))
async def read_thumbnail(proposal_id: DbId, session: SessionDep, settings: SettingsDep, user: CurrentUser) -> Response:
    """What the proposal shows, to set beside the track's representative view."""
    row = get_live_or_404(session, SightingProposal, proposal_id)
    video = settings.data_dir / session.get(Procedure, row.procedure_id).video_file
    data = await run_in_threadpool(frame_outline, video, row.frame, (row.x0, row.y0, row.x1, row.y1), None)
    return Response(data, media_type="image/jpeg", headers={"Cache-Control": "no-store"})
