"""Layer 2 stage: track prompts (the given ones, or every prompt without a track) and attach node
context from Layer 1. A prompt's earlier track is replaced, with what was derived from it."""

from __future__ import annotations

from pydantic import Field
from sqlmodel import col, delete, select

from app.db import session_scope
from app.engines.load import load_engine
from app.models import LesionPrompt, Track, TrackFrameRow
from app.pipeline.linking import FrameNodes, node_context
from app.pipeline.prompts import Prompt
from app.pipeline.tracking import Track as PipelineTrack
from app.pipeline.tracking import track_prompt
from app.workers.context import StageContext
from app.workers.stages import MAX_IDS, Followups, RowId, Stage, StageParams, register
from app.workers.stages.topology import DOC, read_document, topology_dir


class TrackingParams(StageParams):
    # These prompts of the procedure (tracked again if they were); none: every prompt without a track.
    prompt_ids: list[RowId] | None = Field(default=None, max_length=MAX_IDS)


def _prompts(ctx: StageContext) -> list[LesionPrompt]:
    ids = TrackingParams.model_validate(ctx.params).prompt_ids
    with session_scope(write=False) as session:
        query = select(LesionPrompt).where(LesionPrompt.procedure_id == ctx.procedure_id)
        if ids:
            query = query.where(col(LesionPrompt.id).in_(ids))
        else:
            tracked = select(Track.prompt_id).where(Track.procedure_id == ctx.procedure_id,
                                                    col(Track.prompt_id).is_not(None))
            query = query.where(col(LesionPrompt.id).not_in(tracked))
        return list(session.exec(query.order_by(LesionPrompt.frame)).all())


def frame_nodes(ctx: StageContext) -> FrameNodes | None:
    path = topology_dir(ctx)
    return FrameNodes.from_topology(read_document(path)) if (path / DOC).is_file() else None


def track_row(procedure_id: int, prompt_id: int | None, job_id: int | None, track: PipelineTrack,
              nodes: dict) -> Track:
    return Track(
        procedure_id=procedure_id, prompt_id=prompt_id, job_id=job_id, first_frame=track.first,
        representative_frame=track.representative, last_frame=track.last, tracked_frames=len(track.tracked),
        stride=track.stride, source_width=track.source_size[0], source_height=track.source_size[1],
        work_width=track.work_size[0], work_height=track.work_size[1], quality=track.quality, nodes=nodes,
        ended=track.ended, engine_name=str(track.engine.get("name", "")),
        engine_version=str(track.engine.get("version", "")))


def run(ctx: StageContext) -> None:
    prompts = _prompts(ctx)
    if not prompts:
        ctx.progress(1.0, "no prompts to track")
        return
    procedure = ctx.procedure()
    tracker = load_engine("tracker", ctx.settings)
    ctx.set_engine(tracker.name, str(tracker.version))
    nodes = frame_nodes(ctx)
    results = []
    for i, row in enumerate(prompts):
        prompt = Prompt(frame=row.frame, box=(row.x0, row.y0, row.x1, row.y1), label=row.label,
                        source=row.source)

        def report(done: int, bound: int, i=i, row=row) -> None:
            ctx.progress((i + done / max(bound, 1)) / len(prompts),
                         f"prompt {i + 1} of {len(prompts)} (frame {row.frame}): {done} frames")

        track = track_prompt(ctx.video_path(), prompt, tracker, stride=procedure.stride, progress=report,
                             cancelled=ctx.cancelled)
        results.append((row.id, track, node_context(nodes, [f.frame for f in track.tracked])))
    ctx.check_cancel()
    with session_scope() as session:
        session.exec(delete(Track).where(col(Track.prompt_id).in_([r[0] for r in results])))
        for prompt_id, track, context in results:
            row = track_row(ctx.procedure_id, prompt_id, ctx.job_id, track, context)
            session.add(row)
            session.flush()
            session.bulk_insert_mappings(TrackFrameRow, [
                {"track_id": row.id, "frame": f.frame, "x0": f.box[0], "y0": f.box[1], "x1": f.box[2],
                 "y1": f.box[3], "score": f.score, "outside": f.outside, "mask_rle": f.mask_rle}
                for f in track.frames])
    ctx.progress(1.0, f"{len(results)} track(s)")


def then(ctx: StageContext) -> Followups:
    from app.workers.stages import STAGES

    with session_scope(write=False) as session:
        ids = list(session.exec(select(Track.id).where(Track.job_id == ctx.job_id)).all())
    out: Followups = []
    if ids and "local3d" in STAGES:
        out.append(("local3d", {"track_ids": ids}))
    if ids and "identity" in STAGES:
        out.append(("identity", {}))
    return out


register(Stage("tracking", run, then, params=TrackingParams))
