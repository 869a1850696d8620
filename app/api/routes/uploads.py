"""Uploads: a video as one streamed body, or resumable (create, PUT chunks, complete), then registered
as a procedure whose ingest job starts at once."""

from __future__ import annotations

import re
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request, status
from pydantic import BaseModel, Field
from starlette.requests import ClientDisconnect

from app.api.deps import CurrentUser, SessionDep, SettingsDep, WriterUser
from app.api.responses import errors
from app.api.schemas import UploadResult, UploadState
from app.core.fields import Filename, JsonInt, Name
from app.models import AuditEvent, JobPublic, ProcedurePublic, User
from app.services import patients
from app.services.procedures import register_video
from app.services.uploads import ResumableUploads, StoredVideo, UploadError, store_stream

router = APIRouter(prefix="/api", tags=["procedures"])


class UploadComplete(BaseModel):
    # any JSON value is taken here and judged by the patient service, whose messages never quote it
    patient_key: Any = Field(None, description="the patient's pseudonymous key: the new procedure is put under "
                             "that patient (stored only as a keyed hash, as POST /api/procedures/{id}/patient)")


class UploadCreate(BaseModel):
    filename: Filename
    size: JsonInt = Field(gt=0)
    name: Name | None = None


def _upload_error(exc: UploadError) -> HTTPException:
    return HTTPException(status_code=exc.status, detail=exc.detail)


def _gone() -> HTTPException:
    """The sender closed the connection mid-body (a lost network, the page's Cancel aborting its chunk):
    nobody reads this answer, but it is an answer, not an unhandled exception in the log. A streamed
    upload keeps nothing; a chunk keeps what was written of it (whole megabytes), and the upload
    resumes from there."""
    return HTTPException(status_code=400, detail="the connection closed before the end of the body")


def audit(session: SessionDep, user: User, action: str, **detail: object) -> None:
    """A resumable upload lives in files, not rows: its start and discard are audited on their own."""
    session.add(AuditEvent(user_id=user.id, action=action, target_type="upload", target_id=None, detail=detail))
    session.commit()


def _register(session: SessionDep, settings: SettingsDep, user: WriterUser, stored: StoredVideo, filename: str,
              name: str | None, patient_key: Any = None) -> UploadResult:
    procedure, job = register_video(session, settings, user.id, stored, filename, name)
    if patient_key is not None:
        patients.link(session, settings, procedure, patient_key, user)
    return UploadResult(procedure=ProcedurePublic.model_validate(procedure), job=JobPublic.model_validate(job))


@router.post("/procedures", response_model=UploadResult, status_code=status.HTTP_201_CREATED,
             responses=errors(400, 507))
async def upload_procedure(request: Request, session: SessionDep, user: WriterUser, settings: SettingsDep,
                           filename: Annotated[Filename, Query()],
                           name: Annotated[Name | None, Query()] = None) -> UploadResult:
    """Upload a video as the raw request body (streamed to disk; sha256 computed while writing)."""
    length = request.headers.get("content-length")
    try:
        stored = await store_stream(settings, request.stream(), filename, int(length) if length else None)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    except ClientDisconnect:
        raise _gone() from None
    return _register(session, settings, user, stored, filename, name)


@router.post("/uploads", response_model=UploadState, status_code=status.HTTP_201_CREATED,
             responses=errors(409, 507))
def create_upload(body: UploadCreate, session: SessionDep, user: WriterUser, settings: SettingsDep) -> UploadState:
    """Start a resumable upload; then PUT chunks with Content-Range and POST .../complete."""
    try:
        upload = ResumableUploads(settings).create(user.id, body.filename, body.name or "", body.size)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    audit(session, user, "upload_start", upload=upload.id, size=upload.size)
    return UploadState(id=upload.id, filename=upload.filename, size=upload.size, offset=0)


@router.get("/uploads/{upload_id}", response_model=UploadState)
def read_upload(upload_id: str, user: CurrentUser, settings: SettingsDep) -> UploadState:
    """How many bytes the server holds: where a dropped upload resumes."""
    try:
        upload = ResumableUploads(settings).get(upload_id, user.id)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    return UploadState(id=upload.id, filename=upload.filename, size=upload.size, offset=upload.offset)


_CONTENT_RANGE = re.compile(r"bytes (\d{1,20})-(\d{1,20})/(\d{1,20})")


def _content_range(header: str | None, size: int) -> tuple[int, int]:
    """START and END (inclusive) of "bytes START-END/TOTAL"; TOTAL must be the upload's size."""
    match = _CONTENT_RANGE.fullmatch((header or "").strip())
    if match is None:
        raise HTTPException(status_code=400, detail="Content-Range: bytes START-END/TOTAL is required")
    start, end, total = (int(g) for g in match.groups())
    if end < start:
        raise HTTPException(status_code=400, detail=f"Content-Range ends at byte {end}, before its start {start}")
    if total != size:
        raise HTTPException(status_code=400, detail=f"Content-Range's total {total} is not the upload's "
                                                    f"size {size}")
    return start, end


@router.put("/uploads/{upload_id}", response_model=UploadState, responses=errors(400, 409, 416))
async def append_upload(upload_id: str, request: Request, user: WriterUser, settings: SettingsDep) -> UploadState:
    """One chunk, with `Content-Range: bytes START-END/TOTAL`: START is the server's offset, the body
    holds exactly END-START+1 bytes, TOTAL is the size given at creation."""
    uploads = ResumableUploads(settings)
    try:
        upload = uploads.get(upload_id, user.id)
        start, end = _content_range(request.headers.get("content-range"), upload.size)
        offset = await uploads.append(upload, start, end, request.stream())
    except UploadError as exc:
        raise _upload_error(exc) from exc
    except ClientDisconnect:
        raise _gone() from None
    return UploadState(id=upload.id, filename=upload.filename, size=upload.size, offset=offset)


@router.post("/uploads/{upload_id}/complete", response_model=UploadResult, status_code=status.HTTP_201_CREATED,
             responses=errors(409, 422))
def complete_upload(upload_id: str, session: SessionDep, user: WriterUser, settings: SettingsDep,
                    body: UploadComplete | None = None) -> UploadResult:
    """Check the whole video and make it a procedure; with `patient_key`, under that patient (audited).
    A bad key is refused before anything is made, and the upload waits for the next completion."""
    key = body.patient_key if body else None
    if key is not None:
        try:
            patients.key_hash(settings, key)
        except patients.PatientKeyError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
    uploads = ResumableUploads(settings)
    try:
        upload = uploads.get(upload_id, user.id)
        stored = uploads.complete(upload)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    return _register(session, settings, user, stored, upload.filename, upload.name or None, key)


@router.delete("/uploads/{upload_id}", status_code=status.HTTP_204_NO_CONTENT)
def discard_upload(upload_id: str, session: SessionDep, user: WriterUser, settings: SettingsDep) -> None:
    """Cancel an unfinished upload of yours: the bytes the server holds are deleted, and a chunk or a
    completion still under way finds no upload. 404 for an unknown, expired, completed or another
    user's upload (a completed one is a procedure, deleted as one)."""
    uploads = ResumableUploads(settings)
    try:
        uploads.discard(uploads.get(upload_id, user.id))
    except UploadError as exc:
        raise _upload_error(exc) from exc
    audit(session, user, "upload_discard", upload=upload_id)
