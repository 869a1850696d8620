"""For admins: deleted procedures with the decision log they leave behind, and the audit trail
(who deleted, exported, opened a video, logged in or failed to, and when)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from sqlmodel import col, select

from app.api.deps import AdminUser, SessionDep, get_or_404
from app.api.fields import DbId
from app.api.schemas import ArchivedProcedure, ArchivedRecord, AuditEventPublic
from app.core.fields import INT64_MAX, Text
from app.models import AuditEvent, Procedure
from app.services.identity_state import decision_log

router = APIRouter(prefix="/api", tags=["admin"])


@router.get("/archive/procedures", response_model=list[ArchivedProcedure])
def read_archive(session: SessionDep, admin: AdminUser, offset: int = Query(0, ge=0, le=INT64_MAX),
                 limit: int = Query(100, ge=1, le=500)) -> list[Procedure]:
    return list(session.exec(select(Procedure).where(col(Procedure.deleted_at).is_not(None))
                             .order_by(col(Procedure.deleted_at).desc()).offset(offset).limit(limit)).all())


@router.get("/archive/procedures/{procedure_id}", response_model=ArchivedRecord)
def read_archived(procedure_id: DbId, session: SessionDep, admin: AdminUser) -> ArchivedRecord:
    procedure = get_or_404(session, Procedure, procedure_id)
    if procedure.deleted_at is None:
        raise HTTPException(status_code=404, detail=f"procedure {procedure_id} is not deleted; see /api/procedures")
    return ArchivedRecord(procedure=ArchivedProcedure.model_validate(procedure),
                          decisions=decision_log(session, procedure.id))


@router.get("/audit", response_model=list[AuditEventPublic])
def read_audit(session: SessionDep, admin: AdminUser, action: Annotated[Text(64) | None, Query()] = None,
               target_type: Annotated[Text(32) | None, Query()] = None,
               target_id: int | None = Query(None, ge=0, le=INT64_MAX), user_id: int | None = Query(None, ge=0,
                                                                                         le=INT64_MAX),
               offset: int = Query(0, ge=0, le=INT64_MAX), limit: int = Query(200, ge=1, le=1000)) -> list[AuditEvent]:
    """Newest first."""
    query = select(AuditEvent)
    for column, value in ((AuditEvent.action, action), (AuditEvent.target_type, target_type),
                          (AuditEvent.target_id, target_id), (AuditEvent.user_id, user_id)):
        if value is not None:
            query = query.where(column == value)
    return list(session.exec(query.order_by(col(AuditEvent.id).desc()).offset(offset).limit(limit)).all())
