"""Layer 2 stage: track prompts (the given ones, or every prompt without a track) and attach node
context from Layer 1. A prompt's earlier track is replaced, with what was derived from it.

It fans out: one `tracking.prompt` part job per prompt, which any worker may take; each leaves its
track in a file of the shared data dir, and the join writes them all in one transaction."""

from __future__ import annotations

import json
from pathlib import Path

import zstandard
from pydantic import Field
from sqlmodel import col, delete, select

from app.core.db import session_scope
from app.engines.load import load_engine
from app.models import Job, LesionPrompt, Track, TrackFrameRow
from app.pipeline.linking import FrameNodes, node_context
from app.pipeline.tracking import Track as PipelineTrack
from app.pipeline.tracking import track_prompt
from app.pipeline.tracking.prompts import Prompt
from app.workers.context import StageContext
from app.workers.stages import MAX_IDS, Followups, Part, RowId, Stage, StageParams, register, register_part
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


class PromptPartParams(StageParams):
    prompt_id: RowId


def parts(ctx: StageContext) -> list[dict]:
    """One part job per prompt, in frame order (the order the join writes them, so track ids follow the
    prompts however the parts were shared out)."""
    prompts = _prompts(ctx)
    if not prompts:
        ctx.progress(1.0, "no prompts to track")
    return [{"prompt_id": row.id} for row in prompts]


def part_file(ctx: StageContext, job_id: int) -> Path:
    """Where a part leaves its track for the join: the data dir is shared by every worker."""
    return ctx.artifacts() / "tracking" / "parts" / f"job_{job_id}.json.zst"


def run_prompt(ctx: StageContext) -> None:
    """One prompt's track, computed and left for the join (which writes every track of the stage in one
    transaction); nothing is written to the track tables here."""
    prompt_id = PromptPartParams.model_validate(ctx.params).prompt_id
    with session_scope(write=False) as session:
        row = session.get(LesionPrompt, prompt_id)
    if row is None or row.procedure_id != ctx.procedure_id:
        raise ValueError(f"prompt {prompt_id} is gone")
    procedure = ctx.procedure()
    tracker = load_engine("tracker", ctx.settings)
    ctx.set_engine(tracker.name, str(tracker.version))
    prompt = Prompt(frame=row.frame, box=(row.x0, row.y0, row.x1, row.y1), label=row.label, source=row.source)

    def report(done: int, bound: int) -> None:
        ctx.progress(done / max(bound, 1), f"prompt at frame {row.frame}: {done} frames")

    track = track_prompt(ctx.video_path(), prompt, tracker, stride=procedure.stride, progress=report,
                         cancelled=ctx.cancelled)
    ctx.check_cancel()
    columns = track_row(ctx.procedure_id, prompt_id, None, track, node_context(frame_nodes(ctx), [
        f.frame for f in track.tracked])).model_dump(mode="json", exclude={"id", "created_at", "job_id"})
    frames = [{"frame": f.frame, "x0": f.box[0], "y0": f.box[1], "x1": f.box[2], "y1": f.box[3], "score": f.score,
               "outside": f.outside, "mask_rle": f.mask_rle} for f in track.frames]
    path = part_file(ctx, ctx.job_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_bytes(zstandard.ZstdCompressor(level=3).compress(
        json.dumps({"track": columns, "frames": frames}, separators=(",", ":")).encode()))
    partial.replace(path)
    ctx.progress(1.0, f"prompt at frame {row.frame}: {len(track.tracked)} frames tracked")


def join(ctx: StageContext, done: list[Part]) -> None:
    """Every part's track in one transaction, replacing the prompts' earlier tracks (and what was derived
    from them). A prompt deleted while it was tracked is skipped."""
    unpack = zstandard.ZstdDecompressor()
    results = [json.loads(unpack.decompress(part_file(ctx, part.job_id).read_bytes())) for part in done]
    ctx.check_cancel()
    engine = next((part for part in done if part.engine_name), None)  # a part with nothing to do names none
    if engine is not None:
        ctx.set_engine(engine.engine_name, engine.engine_version or "")
    with session_scope() as session:
        prompt_ids = [r["track"]["prompt_id"] for r in results]
        alive = set(session.exec(select(LesionPrompt.id).where(col(LesionPrompt.id).in_(prompt_ids))).all())
        session.exec(delete(Track).where(col(Track.prompt_id).in_(prompt_ids)))
        for result in results:
            if result["track"]["prompt_id"] not in alive:
                continue
            row = Track(**result["track"], job_id=ctx.job_id)
            session.add(row)
            session.flush()
            session.bulk_insert_mappings(TrackFrameRow, [{"track_id": row.id, **f} for f in result["frames"]])
    ctx.progress(1.0, f"{len(alive)} track(s)")


def then(ctx: StageContext) -> Followups:
    from app.workers.stages import STAGES

    with session_scope(write=False) as session:
        ids = list(session.exec(select(Track.id).where(Track.job_id == ctx.job_id)).all())
        parts_done = session.exec(select(Job.id).where(Job.parent_id == ctx.job_id)).all()
    for job_id in parts_done:  # the tracks are in the database now
        part_file(ctx, job_id).unlink(missing_ok=True)
    out: Followups = []
    if ids and "local3d" in STAGES:
        out.append(("local3d", {"track_ids": ids}))
    if ids and "identity" in STAGES:
        out.append(("identity", {}))
    return out


register_part(Stage("tracking.prompt", run_prompt, params=PromptPartParams))
register(Stage("tracking", then=then, params=TrackingParams, parts=parts, part="tracking.prompt", join=join))
