"""Patients: link a procedure to a pseudonymous patient key (in the body only, never in a URL), unlink
it, read the patient's procedures and their links, start a link job, decide cross-procedure lesion
pairs, and export the patient-level record (lesionmap.patient/1)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import request_validation_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from sqlmodel import select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, SettingsDep, WriterUser
from app.api.fields import DbId
from app.api.responses import errors
from app.api.schemas import patient_record_schema
from app.core.fields import JsonInt, Note
from app.models import AuditEvent, CrossDecision, Job, JobPublic, Patient
from app.services import patients as service
from app.services.audit import audit_now
from app.services.cross_exam import (
    LinkRefused,
    check_pair,
    consecutive,
    enqueue_link,
    link_state,
    patient_record,
)

router = APIRouter(prefix="/api", tags=["patients"])
KEY_ROUTE = "/api/procedures/{procedure_id}/patient"
KEY_ROUTES = (KEY_ROUTE, "/api/uploads/{upload_id}/complete")


async def hide_patient_key(request: Request, exc: RequestValidationError) -> JSONResponse:
    """A refused body of a route that takes a patient key is answered without the input, which may
    be the key (FastAPI quotes each refused value)."""
    route = request.scope.get("route")
    if getattr(route, "path", None) not in KEY_ROUTES:
        return await request_validation_exception_handler(request, exc)
    detail = [{k: v for k, v in e.items() if k not in ("input", "ctx")} for e in exc.errors()]
    return JSONResponse(status_code=422, content={"detail": jsonable_encoder(detail)})


class PatientKeyIn(BaseModel):
    # any JSON value is taken here and judged by the service, whose messages never quote it
    patient_key: Any


class PatientLinkOut(BaseModel):
    patient_id: int
    new_patient: bool
    procedures: list[int]


class PatientOfOut(BaseModel):
    patient_id: int | None


class PatientProcedureOut(BaseModel):
    id: int
    name: str
    examined_at: str
    status: str
    frames: int
    fps: float


class PatientOut(BaseModel):
    id: int
    procedures: list[PatientProcedureOut]
    links: list[dict[str, Any]]


class LinkOut(BaseModel):
    """A link of a later procedure to the earlier one, as it stands (docs/cross-exam-format.md)."""
    earlier: int
    later: int
    matches: list[dict[str, Any]]       # per later node: b_node, a_node, confidence, localized_share, frames
    map_nodes: list[int]                 # the earlier's entry-map nodes
    localized_fraction: float | None
    pairs: list[dict[str, Any]]          # every lesion pair: a, b, score, components, proposal, reason, views
    joins: list[dict[str, Any]]          # pairs joined now: a, b, by (auto-merge | physician) and score or user
    queue: list[dict[str, Any]]          # pairs awaiting a decision, strongest first
    decisions: list[dict[str, Any]]      # the log: a, b, action, user, time, note


class LinkCreate(BaseModel):
    earlier_id: DbId
    later_id: DbId


class CrossDecisionCreate(BaseModel):
    earlier_id: DbId
    later_id: DbId
    a: JsonInt
    b: JsonInt
    action: Literal["confirm", "reject", "undo"]
    note: Note = ""


def _get_patient(session: SessionDep, patient_id: int) -> Patient:
    patient = session.get(Patient, patient_id)
    if patient is None:
        raise HTTPException(status_code=404, detail=f"no patient {patient_id}")
    return patient


@router.post(KEY_ROUTE.removeprefix("/api"), response_model=PatientLinkOut, responses=errors(422))
def link_procedure(procedure: ProcedureDep, body: PatientKeyIn, session: SessionDep, settings: SettingsDep,
                   user: WriterUser) -> PatientLinkOut:
    """Put the procedure under the patient of this key (a new patient if none has it); audited. The
    key is stored only as a keyed hash and is never answered back."""
    try:
        patient, created = service.link(session, settings, procedure, body.patient_key, user)
    except service.PatientKeyError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    return PatientLinkOut(patient_id=patient.id, new_patient=created,
                          procedures=[p.id for p in service.procedures_of(session, patient.id)])


@router.delete(KEY_ROUTE.removeprefix("/api"), response_model=PatientOfOut, responses=errors(404))
def unlink_procedure(procedure: ProcedureDep, session: SessionDep, user: WriterUser) -> PatientOfOut:
    """Take the procedure out of its patient (audited); its own record is untouched."""
    patient_id = service.unlink(session, procedure, user)
    if patient_id is None:
        raise HTTPException(status_code=404, detail=f"procedure {procedure.id} belongs to no patient")
    return PatientOfOut(patient_id=patient_id)


@router.get(KEY_ROUTE.removeprefix("/api"), response_model=PatientOfOut)
def read_patient_of(procedure: ProcedureDep, session: SessionDep) -> PatientOfOut:
    return PatientOfOut(patient_id=service.patient_of(session, procedure.id))


def _summary(session: SessionDep, patient_id: int) -> PatientOut:
    procedures = service.procedures_of(session, patient_id)
    links = []
    for earlier, later in consecutive(procedures):
        state = link_state(session, earlier.id, later.id)
        job = session.exec(select(Job).where(Job.procedure_id == later.id, Job.stage == "cross_exam")
                           .order_by(Job.id.desc())).first()
        links.append({"earlier": earlier.id, "later": later.id, "linked": state is not None,
                      "job": None if job is None else JobPublic.model_validate(job).model_dump(mode="json"),
                      "queue": 0 if state is None else len(state.queue)})
    return PatientOut(id=patient_id, links=links, procedures=[
        PatientProcedureOut(id=p.id, name=p.name, examined_at=p.created_at.isoformat(), status=str(p.status),
                            frames=p.frame_count, fps=p.fps) for p in procedures])


@router.get("/patients/{patient_id}", response_model=PatientOut, responses=errors(404))
def read_patient(patient_id: DbId, session: SessionDep, user: CurrentUser) -> PatientOut:
    """The patient's procedures, oldest examination first, and the link of each to the one before."""
    _get_patient(session, patient_id)
    return _summary(session, patient_id)


def _consecutive_pair(session: SessionDep, patient_id: int, earlier_id: int, later_id: int) -> None:
    try:
        check_pair(session, patient_id, earlier_id, later_id)
    except LinkRefused as exc:
        raise HTTPException(status_code=exc.status, detail=exc.detail) from None


@router.post("/patients/{patient_id}/links", response_model=JobPublic, status_code=status.HTTP_201_CREATED,
             responses=errors(404, 409, 422))
def create_link(patient_id: DbId, body: LinkCreate, session: SessionDep, user: WriterUser) -> Job:
    """Start the job that links a later procedure to the earlier one (progress: GET /api/jobs/{id})."""
    _get_patient(session, patient_id)
    try:
        return enqueue_link(session, user, body.earlier_id, body.later_id, patient_id)
    except LinkRefused as exc:
        raise HTTPException(status_code=exc.status, detail=exc.detail) from None


def _link_view(session: SessionDep, earlier_id: int, later_id: int) -> dict[str, Any]:
    state = link_state(session, earlier_id, later_id)
    if state is None:
        raise HTTPException(status_code=404, detail=f"procedure {later_id} has not been linked to {earlier_id} yet")
    corr = state.link.result.get("correspondence", {})
    return {"earlier": earlier_id, "later": later_id, "matches": corr.get("matches", []),
            "map_nodes": corr.get("map_nodes", []),
            "localized_fraction": corr.get("localized_fraction"),
            "pairs": [p.to_dict() for p in state.pairs],
            "joins": [{"a": a, "b": b, **why} for a, b, why in state.joins],
            "queue": [p.to_dict() for p in state.queue], "decisions": state.decisions}


@router.get("/patients/{patient_id}/links/{earlier_id}/{later_id}", response_model=LinkOut,
            responses=errors(404, 422))
def read_link(patient_id: DbId, earlier_id: DbId, later_id: DbId, session: SessionDep, user: CurrentUser
              ) -> dict[str, Any]:
    """The node correspondence, the lesion pairs, the joins in force and the review queue."""
    _get_patient(session, patient_id)
    _consecutive_pair(session, patient_id, earlier_id, later_id)
    return _link_view(session, earlier_id, later_id)


@router.post("/patients/{patient_id}/decisions", response_model=LinkOut, status_code=status.HTTP_201_CREATED,
             responses=errors(404, 422))
def create_cross_decision(patient_id: DbId, body: CrossDecisionCreate, session: SessionDep, user: WriterUser
                          ) -> dict[str, Any]:
    """Confirm, reject or undo a cross-procedure pair (append-only, audited); answers the link as it now
    stands. Each procedure's own decisions are not touched."""
    _get_patient(session, patient_id)
    _consecutive_pair(session, patient_id, body.earlier_id, body.later_id)
    state = link_state(session, body.earlier_id, body.later_id)
    if state is None or not any(p.a == body.a and p.b == body.b for p in state.pairs):
        raise HTTPException(status_code=404, detail=f"lesions {body.a} and {body.b} are not a scored pair of "
                            f"procedures {body.earlier_id} and {body.later_id}")
    session.add(CrossDecision(earlier_id=body.earlier_id, later_id=body.later_id, a=body.a, b=body.b,
                              action=body.action, user_id=user.id, note=body.note))
    session.add(AuditEvent(user_id=user.id, action=f"cross_{body.action}", target_type="patient",
                           target_id=patient_id, detail={"earlier": body.earlier_id, "later": body.later_id,
                                                         "a": body.a, "b": body.b, "note": body.note}))
    session.commit()
    return _link_view(session, body.earlier_id, body.later_id)


@router.get("/patients/{patient_id}/record", responses={**errors(404), 200: {
    "description": "the patient record", "content": {"application/json": {"schema": patient_record_schema()}}}})
async def read_patient_record(patient_id: DbId, session: SessionDep, settings: SettingsDep, user: CurrentUser,
                              download: bool = False) -> JSONResponse:
    """The patient-level record (schema lesionmap.patient/1, app/schemas/patient.schema.json); audited."""
    _get_patient(session, patient_id)
    record = await run_in_threadpool(patient_record, session, settings, patient_id)
    await run_in_threadpool(audit_now, user.id, "export_patient_record", "patient", patient_id)
    headers = {"Content-Disposition": f'attachment; filename="patient-record-{patient_id}.json"'} if download else {}
    return JSONResponse(record, headers=headers)

