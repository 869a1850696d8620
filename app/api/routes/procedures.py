"""Procedures: list, read, delete, the frame registry, the video. Uploads are in `uploads.py`."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query, status
from fastapi.responses import FileResponse
from pydantic import BaseModel
from sqlmodel import func, select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, SettingsDep, WriterUser
from app.models import (
    AuditEvent,
    Procedure,
    ProcedurePublic,
    ProceduresPublic,
    RegistryFrame,
)

router = APIRouter(prefix="/api", tags=["procedures"])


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
