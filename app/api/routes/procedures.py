"""Procedures: list, read, delete, the frame registry, the video. Uploads are in `uploads.py`."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from sqlmodel import func, select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, SettingsDep, WriterUser
from app.api.responses import errors
from app.api.schemas import RegistryPublic, binary
from app.core.fields import INT64_MAX
from app.models import (
    Procedure,
    ProcedurePublic,
    ProceduresPublic,
    RegistryFrame,
)
from app.services import procedures
from app.services.audit import audit_now
from app.services.procedures import live, may_delete

router = APIRouter(prefix="/api", tags=["procedures"])


@router.get("/procedures", response_model=ProceduresPublic)
def read_procedures(session: SessionDep, user: CurrentUser, offset: int = Query(0, ge=0, le=INT64_MAX),
                    limit: int = Query(100, ge=1, le=500)) -> ProceduresPublic:
    count = session.exec(live(select(func.count()).select_from(Procedure))).one()
    rows = session.exec(live(select(Procedure)).order_by(Procedure.id.desc()).offset(offset).limit(limit)).all()
    return ProceduresPublic(data=[ProcedurePublic.model_validate(p) for p in rows], count=count)


@router.get("/procedures/{procedure_id}", response_model=ProcedurePublic)
def read_procedure(procedure: ProcedureDep) -> Procedure:
    return procedure


@router.delete("/procedures/{procedure_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_procedure(procedure: ProcedureDep, session: SessionDep, user: WriterUser,
                     settings: SettingsDep) -> None:
    """Removes the video, the artifacts and the derived layers; the decision log stays as an archive
    (`GET /api/archive/procedures`). Only the owner or an admin may delete."""
    if not may_delete(user, procedure):
        raise HTTPException(status_code=403, detail="only the physician who uploaded it, or an admin, may delete it")
    procedures.delete_procedure(session, settings, procedure, user)


@router.get("/procedures/{procedure_id}/registry", response_model=RegistryPublic)
def read_registry(procedure: ProcedureDep, session: SessionDep, offset: int = Query(0, ge=0, le=INT64_MAX),
                  limit: int = Query(50000, ge=1, le=100000)) -> RegistryPublic:
    """Registry index offset+i <-> video_frames[i] <-> timestamps_s[i], as compact arrays."""
    count = session.exec(select(func.count()).select_from(RegistryFrame)
                         .where(RegistryFrame.procedure_id == procedure.id)).one()
    rows = session.exec(select(RegistryFrame.video_frame, RegistryFrame.timestamp_s)
                        .where(RegistryFrame.procedure_id == procedure.id)
                        .order_by(RegistryFrame.registry_index).offset(offset).limit(limit)).all()
    return RegistryPublic(stride=procedure.stride, count=count, offset=offset,
                          video_frames=[r[0] for r in rows], timestamps_s=[round(r[1], 6) for r in rows])


@router.get("/procedures/{procedure_id}/video", response_class=FileResponse,
            responses={**binary("video/*", "the uploaded video, typed by its file name (video/mp4, ...)"),
                       206: {**binary("video/*", "")[200], "description": "the byte range a Range header asked for"},
                       **errors(400, 416)})
async def read_video(procedure: ProcedureDep, settings: SettingsDep, user: CurrentUser,
               request: Request) -> FileResponse:
    """The uploaded file, with Range support for the browser's player. Each opening (no Range, or a
    Range from byte 0) is audited; the player's seeks are not."""
    path = settings.data_dir / procedure.video_file
    if not path.is_file():
        raise HTTPException(status_code=404, detail="the video file is missing from the data directory")
    if request.headers.get("range", "bytes=0-").startswith("bytes=0-"):  # an opening, not a seek
        await run_in_threadpool(audit_now, user.id, "read_video", "procedure", procedure.id)
    return FileResponse(path, filename=procedure.original_filename or path.name)
