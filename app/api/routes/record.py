"""The lesion record JSON of a procedure (what the "Export JSON" button downloads)."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, SettingsDep
from app.api.schemas import record_schema
from app.services.audit import audit_now
from app.services.record import record_for

router = APIRouter(prefix="/api", tags=["record"])


@router.get("/procedures/{procedure_id}/record",
            responses={200: {"description": "the lesion record",
                             "content": {"application/json": {"schema": record_schema()}}}})
async def read_record(procedure: ProcedureDep, session: SessionDep, settings: SettingsDep, user: CurrentUser,
                      images: Literal["none", "url", "datauri"] = "url", download: bool = False) -> JSONResponse:
    """The lesion record (schema lesionmap.record/1, app/schemas/record.schema.json). `images` chooses
    how representative frames appear: API URLs, embedded data URIs, or not at all."""
    record = await run_in_threadpool(record_for, session, procedure, settings, images)
    await run_in_threadpool(audit_now, user.id, "export_record", "procedure", procedure.id, images=images)
    headers = {"Content-Disposition": f'attachment; filename="lesion-record-{procedure.id}.json"'} if download else {}
    return JSONResponse(record, headers=headers)
