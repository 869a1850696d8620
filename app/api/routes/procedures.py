"""Procedures: upload (streaming or resumable), list, read, delete, the frame registry, the video."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query, Request, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field
from sqlmodel import func, select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, SettingsDep, WriterUser
from app.models import (
    AuditEvent,
    JobPublic,
    Procedure,
    ProcedurePublic,
    ProceduresPublic,
    RegistryFrame,
)
from app.procedures import register_video
from app.uploads import ResumableUploads, StoredVideo, UploadError, store_stream

router = APIRouter(prefix="/api", tags=["procedures"])


class UploadResult(BaseModel):
    procedure: ProcedurePublic
    job: JobPublic


class UploadCreate(BaseModel):
    filename: str = Field(min_length=1, max_length=255)
    size: int = Field(gt=0)
    name: str | None = Field(default=None, max_length=255)


class UploadState(BaseModel):
    id: str
    filename: str
    size: int
    offset: int


def _upload_error(exc: UploadError) -> HTTPException:
    return HTTPException(status_code=exc.status, detail=exc.detail)


def _register(session: SessionDep, user: WriterUser, stored: StoredVideo, filename: str,
              name: str | None) -> UploadResult:
    procedure, job = register_video(session, user.id, stored, filename, name)
    return UploadResult(procedure=ProcedurePublic.model_validate(procedure), job=JobPublic.model_validate(job))


@router.post("/procedures", response_model=UploadResult, status_code=status.HTTP_201_CREATED)
async def upload_procedure(request: Request, session: SessionDep, user: WriterUser, settings: SettingsDep,
                           filename: str = Query(min_length=1, max_length=255),
                           name: str | None = Query(default=None, max_length=255)) -> UploadResult:
    """Upload a video as the raw request body (streamed to disk; sha256 computed while writing)."""
    length = request.headers.get("content-length")
    try:
        stored = await store_stream(settings, request.stream(), filename, int(length) if length else None)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    return _register(session, user, stored, filename, name)


@router.post("/uploads", response_model=UploadState, status_code=status.HTTP_201_CREATED)
def create_upload(body: UploadCreate, user: WriterUser, settings: SettingsDep) -> UploadState:
    """Start a resumable upload; then PUT chunks with Content-Range and POST .../complete."""
    try:
        upload = ResumableUploads(settings).create(user.id, body.filename, body.name or "", body.size)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    return UploadState(id=upload.id, filename=upload.filename, size=upload.size, offset=0)


@router.get("/uploads/{upload_id}", response_model=UploadState)
def read_upload(upload_id: str, user: CurrentUser, settings: SettingsDep) -> UploadState:
    """How many bytes the server holds: where a dropped upload resumes."""
    try:
        upload = ResumableUploads(settings).get(upload_id, user.id)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    return UploadState(id=upload.id, filename=upload.filename, size=upload.size, offset=upload.offset)


def _content_range_start(header: str | None) -> int:
    # "bytes START-END/TOTAL"
    try:
        unit, _, rng = (header or "").partition(" ")
        if unit != "bytes":
            raise ValueError
        return int(rng.split("-", 1)[0])
    except ValueError as exc:
        raise HTTPException(status_code=400, detail="Content-Range: bytes START-END/TOTAL is required") from exc


@router.put("/uploads/{upload_id}", response_model=UploadState)
async def append_upload(upload_id: str, request: Request, user: WriterUser, settings: SettingsDep) -> UploadState:
    uploads = ResumableUploads(settings)
    try:
        upload = uploads.get(upload_id, user.id)
        offset = await uploads.append(upload, _content_range_start(request.headers.get("content-range")),
                                      request.stream())
    except UploadError as exc:
        raise _upload_error(exc) from exc
    return UploadState(id=upload.id, filename=upload.filename, size=upload.size, offset=offset)


@router.post("/uploads/{upload_id}/complete", response_model=UploadResult, status_code=status.HTTP_201_CREATED)
def complete_upload(upload_id: str, session: SessionDep, user: WriterUser, settings: SettingsDep) -> UploadResult:
    uploads = ResumableUploads(settings)
    try:
        upload = uploads.get(upload_id, user.id)
        stored = uploads.complete(upload)
    except UploadError as exc:
        raise _upload_error(exc) from exc
    return _register(session, user, stored, upload.filename, upload.name or None)


@router.delete("/uploads/{upload_id}", status_code=status.HTTP_204_NO_CONTENT)
def discard_upload(upload_id: str, user: WriterUser, settings: SettingsDep) -> None:
    uploads = ResumableUploads(settings)
    try:
        uploads.discard(uploads.get(upload_id, user.id))
    except UploadError as exc:
        raise _upload_error(exc) from exc


@router.get("/procedures", response_model=ProceduresPublic)
def read_procedures(session: SessionDep, user: CurrentUser, offset: int = Query(0, ge=0),
                    limit: int = Query(100, ge=1, le=500)) -> ProceduresPublic:
    count = session.exec(select(func.count()).select_from(Procedure)).one()
    rows = session.exec(select(Procedure).order_by(Procedure.id.desc()).offset(offset).limit(limit)).all()
    return ProceduresPublic(data=[ProcedurePublic.model_validate(p) for p in rows], count=count)


@router.get("/procedures/{procedure_id}", response_model=ProcedurePublic)
def read_procedure(procedure: ProcedureDep) -> Procedure:
    return procedure


@router.delete("/procedures/{procedure_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_procedure(procedure: ProcedureDep, session: SessionDep, user: WriterUser,
                     settings: SettingsDep) -> None:
    video = settings.data_dir / procedure.video_file
    session.add(AuditEvent(user_id=user.id, action="delete", target_type="procedure", target_id=procedure.id,
                           detail={"sha256": procedure.sha256}))
    session.delete(procedure)
    session.commit()
    others = session.exec(select(func.count()).select_from(Procedure)
                          .where(Procedure.video_file == procedure.video_file)).one()
    if not others:
        video.unlink(missing_ok=True)


class RegistryPublic(BaseModel):
    stride: int
    count: int
    offset: int
    video_frames: list[int]
    timestamps_s: list[float]


@router.get("/procedures/{procedure_id}/registry", response_model=RegistryPublic)
def read_registry(procedure: ProcedureDep, session: SessionDep, offset: int = Query(0, ge=0),
                  limit: int = Query(50000, ge=1, le=100000)) -> RegistryPublic:
    """Registry index offset+i <-> video_frames[i] <-> timestamps_s[i], as compact arrays."""
    count = session.exec(select(func.count()).select_from(RegistryFrame)
                         .where(RegistryFrame.procedure_id == procedure.id)).one()
    rows = session.exec(select(RegistryFrame.video_frame, RegistryFrame.timestamp_s)
                        .where(RegistryFrame.procedure_id == procedure.id)
                        .order_by(RegistryFrame.registry_index).offset(offset).limit(limit)).all()
    return RegistryPublic(stride=procedure.stride, count=count, offset=offset,
                          video_frames=[r[0] for r in rows], timestamps_s=[round(r[1], 6) for r in rows])


@router.get("/procedures/{procedure_id}/video")
def read_video(procedure: ProcedureDep, settings: SettingsDep) -> FileResponse:
    """The uploaded file, with Range support for the browser's player."""
    path = settings.data_dir / procedure.video_file
    if not path.is_file():
        raise HTTPException(status_code=404, detail="the video file is missing from the data directory")
    return FileResponse(path, filename=procedure.original_filename or path.name)
