"""Ingest: exact frame count and timestamps from the packets, stride, and the frame registry."""

from __future__ import annotations

from sqlmodel import delete

from app.core.db import session_scope
from app.models import Procedure, ProcedureStatus, RegistryFrame
from app.pipeline.video import scan
from app.workers.context import StageContext
from app.workers.stages import Followups, Stage, register


def run(ctx: StageContext) -> None:
    ctx.progress(0.05, "reading the video's frame table")
    info, times = scan(ctx.video_path())
    stride = ctx.settings.stride_for(info.frame_count)
    ctx.progress(0.6, f"{info.frame_count} frames at {info.fps:.2f} fps; registry stride {stride}")
    rows = [
        {"procedure_id": ctx.procedure_id, "registry_index": r, "video_frame": v, "timestamp_s": float(times[v])}
        for r, v in enumerate(range(0, info.frame_count, stride))
    ]
    with session_scope() as session:
        procedure = session.get(Procedure, ctx.procedure_id)
        procedure.fps, procedure.frame_count = info.fps, info.frame_count
        procedure.width, procedure.height, procedure.codec = info.width, info.height, info.codec
        procedure.stride = stride
        procedure.status = ProcedureStatus.ready
        session.exec(delete(RegistryFrame).where(RegistryFrame.procedure_id == ctx.procedure_id))
        session.bulk_insert_mappings(RegistryFrame, rows)
    ctx.progress(1.0, f"ready: {info.frame_count} frames, {len(rows)} in the registry")


def then(ctx: StageContext) -> Followups:
    from app.workers.stages import STAGES

    return [("topology", {})] if "topology" in STAGES else []


def on_failure(ctx: StageContext, error: str) -> None:
    with session_scope() as session:
        procedure = session.get(Procedure, ctx.procedure_id)
        procedure.status = ProcedureStatus.failed


register(Stage("ingest", run, then, on_failure))
