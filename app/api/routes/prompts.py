"""Lesion prompts: boxes drawn by the physician, or imported from PASCAL VOC XML / a JSON file."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Query, UploadFile, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field
from sqlmodel import col, select

from app.api.deps import CurrentUser, ProcedureDep, SessionDep, WriterUser, get_live_or_404
from app.api.fields import DbId
from app.api.responses import errors
from app.api.schemas import ImportResult
from app.core.fields import INT64_MAX, MAX_PROMPTS_PER_REQUEST, JsonFloat, JsonInt, Label
from app.models import AuditEvent, LesionPrompt, Procedure, PromptPublic, Track
from app.pipeline.tracking.prompts import (
    MAX_XML_BYTES,
    Prompt,
    PromptImportError,
    is_voc_name,
    load_voc_parts,
    make_prompt,
    parse_prompt_json,
    seed_prompts,
)

router = APIRouter(prefix="/api", tags=["prompts"])

MAX_VOC_FILES = 100_000
# Each prompt becomes a track, and tracking one reads its whole stretch of video: a batch beyond
# MAX_PROMPTS_PER_REQUEST is a mistake (every box of a VOC folder instead of one seed per appearance).

Frame = Annotated[JsonInt, Field(ge=0, le=INT64_MAX, description="video frame index")]


class PromptCreate(BaseModel):
    frame: Frame
    box: list[JsonFloat] = Field(min_length=4, max_length=4, description="x0, y0, x1, y1 in source pixels")
    label: Label | None = None


class PromptUpdate(BaseModel):
    frame: Frame | None = None
    box: list[JsonFloat] | None = Field(default=None, min_length=4, max_length=4)
    label: Label | None = None


def _checked(procedure: Procedure, frame: int, box: list[float], label: str | None, source: str = "api",
             unique_id: str | None = None) -> Prompt:
    try:
        return make_prompt(frame, box, label, source, unique_id, width=procedure.width,
                           height=procedure.height, frame_count=procedure.frame_count)
    except ValueError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from exc


def _row(procedure: Procedure, prompt: Prompt, user_id: int) -> LesionPrompt:
    x0, y0, x1, y1 = prompt.box
    return LesionPrompt(procedure_id=procedure.id, frame=prompt.frame, x0=x0, y0=y0, x1=x1, y1=y1,
                        label=prompt.label, source=prompt.source, unique_id=prompt.unique_id,
                        created_by=user_id)


def _public(session: SessionDep, rows: list[LesionPrompt]) -> list[PromptPublic]:
    ids = [r.id for r in rows]
    tracks = dict(session.exec(select(Track.prompt_id, Track.id).where(col(Track.prompt_id).in_(ids))).all())
    return [PromptPublic.model_validate(r, update={"track_id": tracks.get(r.id)}) for r in rows]


def _save(session: SessionDep, procedure: Procedure, prompts: list[Prompt], user_id: int,
          action: str) -> list[PromptPublic]:
    rows = [_row(procedure, p, user_id) for p in prompts]
    session.add_all(rows)
    session.add(AuditEvent(user_id=user_id, action=action, target_type="procedure", target_id=procedure.id,
                           detail={"prompts": len(rows)}))
    session.commit()
    for r in rows:
        session.refresh(r)
    return _public(session, rows)


@router.get("/procedures/{procedure_id}/prompts", response_model=list[PromptPublic])
def read_prompts(procedure: ProcedureDep, session: SessionDep,
                 frame: int | None = Query(default=None, ge=0, le=INT64_MAX)) -> list[PromptPublic]:
    query = select(LesionPrompt).where(LesionPrompt.procedure_id == procedure.id)
    if frame is not None:
        query = query.where(LesionPrompt.frame == frame)
    return _public(session, list(session.exec(query.order_by(LesionPrompt.frame, LesionPrompt.id)).all()))


@router.post("/procedures/{procedure_id}/prompts", response_model=PromptPublic,
             status_code=status.HTTP_201_CREATED)
def create_prompt(procedure: ProcedureDep, body: PromptCreate, session: SessionDep, user: WriterUser):
    prompt = _checked(procedure, body.frame, body.box, body.label)
    return _save(session, procedure, [prompt], user.id, "prompt_create")[0]


@router.patch("/prompts/{prompt_id}", response_model=PromptPublic)
def update_prompt(prompt_id: DbId, body: PromptUpdate, session: SessionDep, user: WriterUser):
    """Move or resize a box. Its track (if any) is kept until it is tracked again."""
    row = get_live_or_404(session, LesionPrompt, prompt_id)
    procedure = session.get(Procedure, row.procedure_id)
    prompt = _checked(procedure, row.frame if body.frame is None else body.frame,
                      body.box or [row.x0, row.y0, row.x1, row.y1],
                      body.label if "label" in body.model_fields_set else row.label)
    row.frame, (row.x0, row.y0, row.x1, row.y1), row.label = prompt.frame, prompt.box, prompt.label
    session.add(row)
    session.add(AuditEvent(user_id=user.id, action="prompt_update", target_type="prompt", target_id=row.id,
                           detail=body.model_dump(exclude_unset=True)))
    session.commit()
    session.refresh(row)
    return _public(session, [row])[0]


@router.delete("/prompts/{prompt_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_prompt(prompt_id: DbId, session: SessionDep, user: WriterUser) -> None:
    """Deletes the box and the track made from it."""
    row = get_live_or_404(session, LesionPrompt, prompt_id)
    session.add(AuditEvent(user_id=user.id, action="prompt_delete", target_type="prompt", target_id=row.id,
                           detail={"frame": row.frame, "box": [row.x0, row.y0, row.x1, row.y1]}))
    session.delete(row)
    session.commit()


def _too_many(count: int) -> HTTPException:
    return HTTPException(status_code=422, detail=f"{count} prompts in one request; at most "
                                                 f"{MAX_PROMPTS_PER_REQUEST} (one seed box per lesion appearance)")


@router.post("/procedures/{procedure_id}/prompts/json", response_model=ImportResult,
             status_code=status.HTTP_201_CREATED)
def import_prompts_json(procedure: ProcedureDep, session: SessionDep, user: WriterUser,
                        body: list[dict] = Body(max_length=MAX_PROMPTS_PER_REQUEST)) -> ImportResult:
    """`[{"frame": int, "box": [x0, y0, x1, y1], "label": str?}]`; all or nothing."""
    try:
        prompts = parse_prompt_json(body, "body", procedure.width, procedure.height, procedure.frame_count)
    except PromptImportError as exc:
        raise HTTPException(status_code=422, detail={"message": "nothing imported",
                                                     "problems": [list(p) for p in exc.problems]}) from exc
    saved = _save(session, procedure, prompts, user.id, "prompt_import_json")
    return ImportResult(boxes_read=len(prompts), prompts_created=len(saved), prompts=saved)


@router.post("/procedures/{procedure_id}/prompts/voc", response_model=ImportResult,
             status_code=status.HTTP_201_CREATED, responses=errors(400),
             # Starlette's multipart default stops at 1,000 files (400); a procedure has one per frame.
             form_limits={"max_files": MAX_VOC_FILES + 1})
async def import_prompts_voc(procedure: ProcedureDep, files: list[UploadFile], session: SessionDep,
                             user: WriterUser, every_box: bool = False) -> ImportResult:
    """PASCAL VOC XML files (REAL-Colon style, one per frame). By default only the first box of each
    appearance of a lesion becomes a prompt (a lesion is boxed on every frame it is visible);
    `every_box=true` imports them all. Any malformed file: nothing is imported, every bad file named."""
    if len(files) > MAX_VOC_FILES:
        raise HTTPException(status_code=413, detail=f"at most {MAX_VOC_FILES} files per import")
    parts = []
    for upload in files:
        name = upload.filename or ""
        # One byte over the cap is enough to refuse the file; what is past it is never read.
        parts.append((name, await upload.read(MAX_XML_BYTES + 1) if is_voc_name(name) else b""))
    try:
        # Parsing thousands of files is CPU work: off the event loop, which serves everyone else.
        boxes = await run_in_threadpool(load_voc_parts, parts, procedure.width, procedure.height,
                                        procedure.frame_count)
    except PromptImportError as exc:
        raise HTTPException(status_code=422, detail={"message": "nothing imported",
                                                     "problems": [list(p) for p in exc.problems]}) from exc
    prompts = boxes if every_box else seed_prompts(boxes, width=procedure.width, height=procedure.height)
    if len(prompts) > MAX_PROMPTS_PER_REQUEST:
        raise _too_many(len(prompts))
    saved = await run_in_threadpool(_save, session, procedure, prompts, user.id, "prompt_import_voc")
    return ImportResult(boxes_read=len(boxes), prompts_created=len(saved), prompts=saved)


@router.get("/prompts/{prompt_id}", response_model=PromptPublic)
def read_prompt(prompt_id: DbId, session: SessionDep, user: CurrentUser) -> PromptPublic:
    return _public(session, [get_live_or_404(session, LesionPrompt, prompt_id)])[0]
