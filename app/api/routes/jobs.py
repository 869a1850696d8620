"""Jobs: list per procedure, read, enqueue a stage, cancel, retry."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel, Field, ValidationError
from sqlmodel import func, select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, WriterUser, get_live_or_404
from app.api.fields import DbId
from app.api.responses import errors
from app.core.fields import Text
from app.models import AuditEvent, Job, JobPublic, JobsPublic
from app.services.cross_exam import LinkRefused, enqueue_link
from app.stages import STAGES
from app.workers import runner

router = APIRouter(prefix="/api", tags=["jobs"])


class JobCreate(BaseModel):
    stage: Text(32, min_length=1)
    params: dict[str, Any] = Field(default_factory=dict, description="the stage's params (see each stage's "
                                   "model in app/stages); a key the stage does not read is refused")


def _checked_params(stage: str, params: dict[str, Any], frame_count: int | None) -> dict[str, Any]:
    """The params as the stage will read them, or a 422 naming each bad one."""
    try:
        model = STAGES[stage].params.model_validate(params)
    except ValidationError as exc:
        problems = [{"param": ".".join(str(p) for p in e["loc"]), "problem": e["msg"]}
                    for e in exc.errors(include_url=False, include_input=False)]
        raise HTTPException(status_code=422, detail={"message": f"bad params for the {stage} stage",
                                                     "problems": problems}) from exc
    problems = model.problems(frame_count)
    if problems:
        raise HTTPException(status_code=422, detail={"message": f"bad params for the {stage} stage",
                                                     "problems": [{"problem": p} for p in problems]})
    return model.model_dump(exclude_unset=True)


@router.get("/procedures/{procedure_id}/jobs", response_model=JobsPublic)
def read_procedure_jobs(procedure: ProcedureDep, session: SessionDep) -> JobsPublic:
    rows = session.exec(select(Job).where(Job.procedure_id == procedure.id).order_by(Job.id)).all()
    return JobsPublic(data=[JobPublic.model_validate(j) for j in rows], count=len(rows))


@router.post("/procedures/{procedure_id}/jobs", response_model=JobPublic, status_code=status.HTTP_201_CREATED,
             responses=errors(409, 422))
def create_job(procedure: ProcedureDep, body: JobCreate, session: SessionDep, user: WriterUser) -> Job:
    if body.stage not in STAGES:
        raise HTTPException(status_code=422, detail=f"unknown stage {body.stage!r}; one of {sorted(STAGES)}")
    params = _checked_params(body.stage, body.params, procedure.frame_count)
    if body.stage == "cross_exam":
        # the patient rules hold here too: one patient, consecutive examinations
        try:
            return enqueue_link(session, user, params["earlier"], procedure.id)
        except LinkRefused as exc:
            raise HTTPException(status_code=exc.status, detail=exc.detail) from None
    running = session.exec(select(func.count()).select_from(Job).where(
        Job.procedure_id == procedure.id, Job.stage == body.stage, Job.status.in_(["queued", "running", "waiting"]))).one()
    if running:
        raise HTTPException(status_code=409, detail=f"a {body.stage} job is already queued or running")
    session.add(AuditEvent(user_id=user.id, action="enqueue", target_type="procedure", target_id=procedure.id,
                           detail={"stage": body.stage, "params": params}))
    job = runner.enqueue(session, procedure.id, body.stage, params)
    session.refresh(job)
    return job


@router.get("/jobs/{job_id}", response_model=JobPublic)
def read_job(job_id: DbId, session: SessionDep, user: CurrentUser) -> Job:
    return get_live_or_404(session, Job, job_id)


@router.post("/jobs/{job_id}/cancel", response_model=JobPublic, responses=errors(409))
def cancel_job(job_id: DbId, session: SessionDep, user: WriterUser) -> Job:
    job = get_live_or_404(session, Job, job_id)
    if job.status in ("done", "failed", "cancelled"):
        raise HTTPException(status_code=409, detail=f"the job is already {job.status}")
    session.add(AuditEvent(user_id=user.id, action="cancel", target_type="job", target_id=job.id))
    return runner.request_cancel(session, job)


@router.post("/jobs/{job_id}/retry", response_model=JobPublic, responses=errors(409))
def retry_job(job_id: DbId, session: SessionDep, user: WriterUser) -> Job:
    job = get_live_or_404(session, Job, job_id)
    try:
        session.add(AuditEvent(user_id=user.id, action="retry", target_type="job", target_id=job.id))
        return runner.retry(session, job)
    except ValueError as exc:
        raise HTTPException(status_code=409, detail=str(exc)) from exc
