"""Layer 1 API: run summary and variant table, nodes with key frames, assignments as compact
arrays, revisit events (paged), and moving the entry cut (re-runs localization)."""

from __future__ import annotations

import json
import threading
from functools import lru_cache
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Query, status
from pydantic import BaseModel, Field
from sqlmodel import func, select

from app.api.deps import ProcedureDep, SessionDep, SettingsDep, WriterUser
from app.api.schemas import Assignments, NodeGrowth, RevisitPublic, RevisitsPublic, TopologySummary
from app.core.fields import INT64_MAX, JsonInt, Text
from app.models import AuditEvent, JobPublic, NodePublic, RevisitEvent, TopologyRun, TopoNode
from app.pipeline.topology.result import DOCUMENT
from app.workers.runner import enqueue

router = APIRouter(prefix="/api/procedures/{procedure_id}/topology", tags=["topology"])


def _run(session: SessionDep, procedure_id: int) -> TopologyRun:
    run = session.exec(select(TopologyRun).where(TopologyRun.procedure_id == procedure_id)).first()
    if run is None:
        raise HTTPException(status_code=404, detail="no topology yet: the topology job has not finished")
    return run


@lru_cache(maxsize=8)
def _document(path: str, mtime_ns: int) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


_parse_lock = threading.Lock()


def document(settings: SettingsDep, run: TopologyRun) -> dict[str, Any]:
    path = settings.data_dir / run.artifact_dir / DOCUMENT
    with _parse_lock:  # the viewer's parallel first requests parse a large file once, not each
        return _document(str(path), path.stat().st_mtime_ns)


@router.get("", response_model=TopologySummary)
def read_topology(procedure: ProcedureDep, session: SessionDep) -> TopologyRun:
    return _run(session, procedure.id)


@router.get("/nodes", response_model=list[NodePublic])
def read_nodes(procedure: ProcedureDep, session: SessionDep) -> list[TopoNode]:
    _run(session, procedure.id)
    return list(session.exec(select(TopoNode).where(TopoNode.procedure_id == procedure.id)
                             .order_by(TopoNode.node_id)).all())


@router.get("/growth", response_model=NodeGrowth)
def read_growth(procedure: ProcedureDep, session: SessionDep, settings: SettingsDep) -> NodeGrowth:
    """Node count against the procedure's progress (the forward-only growth curve)."""
    return NodeGrowth.model_validate(document(settings, _run(session, procedure.id))["node_growth"])


@router.get("/assignments", response_model=Assignments)
def read_assignments(procedure: ProcedureDep, session: SessionDep, settings: SettingsDep,
                     variant: Text(64) | None = None) -> Assignments:
    """Every query frame of a variant: video_frame[i], node[i] (null = not localized), mass[i]."""
    run = _run(session, procedure.id)
    doc = document(settings, run)
    name = variant or run.adopted_variant
    if name not in doc["variants"]:
        raise HTTPException(status_code=404, detail=f"unknown variant {name!r}; one of {sorted(doc['variants'])}")
    v = doc["variants"][name]
    return Assignments.model_validate({"variant": name, "map": v["map"], "gate": v["gate"],
                                       "entry_cut": doc["entry_cut"], "summary": v["summary"], **v["assignments"]})


@router.get("/revisits", response_model=RevisitsPublic)
def read_revisits(procedure: ProcedureDep, session: SessionDep, variant: Text(64) | None = None,
                  offset: int = Query(0, ge=0, le=INT64_MAX), limit: int = Query(500, ge=1, le=5000)) -> RevisitsPublic:
    run = _run(session, procedure.id)
    name = variant or run.adopted_variant
    where = (RevisitEvent.procedure_id == procedure.id, RevisitEvent.variant == name)
    count = session.exec(select(func.count()).select_from(RevisitEvent).where(*where)).one()
    rows = session.exec(select(RevisitEvent).where(*where).order_by(RevisitEvent.video_frame)
                        .offset(offset).limit(limit)).all()
    return RevisitsPublic(variant=name, count=count, offset=offset, data=[
        RevisitPublic(video_frame=r.video_frame, registry_index=r.registry_index, node=r.node_id, gap=r.gap)
        for r in rows])


class CutBody(BaseModel):
    video_frame: JsonInt = Field(ge=0, le=INT64_MAX, description="the video frame at which insertion ends")


@router.post("/cut", response_model=JobPublic, status_code=status.HTTP_202_ACCEPTED)
def set_entry_cut(procedure: ProcedureDep, body: CutBody, session: SessionDep, user: WriterUser):
    """Set the end of insertion; re-localizes against the new entry map in a `localize` job."""
    _run(session, procedure.id)
    if body.video_frame >= procedure.frame_count:
        raise HTTPException(status_code=422, detail=f"frame {body.video_frame} is beyond the last frame "
                                                    f"{procedure.frame_count - 1}")
    session.add(AuditEvent(user_id=user.id, action="entry_cut", target_type="procedure",
                           target_id=procedure.id, detail={"video_frame": body.video_frame}))
    job = enqueue(session, procedure.id, "localize", {"entry_cut_frame": body.video_frame})
    session.refresh(job)
    return job
