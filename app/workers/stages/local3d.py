"""Layer 3 stage: reconstruct each track's interval (subsampled to a cap, with its masks) into one
point cloud in the representative camera; write PLY + .viser, and fill the track's local-3D flag.

It fans out: one `local3d.track` part job per track, which any worker may take; each part writes its
own track's cloud (no part touches another's rows)."""

from __future__ import annotations

from pydantic import Field
from sqlmodel import col, delete, select

from app.core.db import session_scope
from app.engines.load import load_engine
from app.models import LocalCloudRow, Track, TrackFrameRow
from app.pipeline.assemble import FrameBox, local3d_inputs, quality_with_local3d, write_cloud_dir
from app.pipeline.local3d import default_intrinsics, reconstruct_track
from app.workers.context import StageContext
from app.workers.stages import MAX_IDS, Part, RowId, Stage, StageParams, register, register_part


class Local3dParams(StageParams):
    # These tracks of the procedure; none: every track with tracked frames.
    track_ids: list[RowId] | None = Field(default=None, max_length=MAX_IDS)


def frame_boxes(rows: list[TrackFrameRow]) -> list[FrameBox]:
    return [FrameBox(r.frame, (r.x0, r.y0, r.x1, r.y1), r.outside, r.mask_rle) for r in rows]


class TrackPartParams(StageParams):
    track_id: RowId


def parts(ctx: StageContext) -> list[dict]:
    """One part job per track with tracked frames."""
    ids = Local3dParams.model_validate(ctx.params).track_ids
    with session_scope(write=False) as session:
        query = select(Track.id).where(Track.procedure_id == ctx.procedure_id, col(Track.tracked_frames) > 0)
        if ids:
            query = query.where(col(Track.id).in_(ids))
        tracks = list(session.exec(query.order_by(Track.id)).all())
    if not tracks:
        ctx.progress(1.0, "no tracks to reconstruct")
    return [{"track_id": track_id} for track_id in tracks]


def run_track(ctx: StageContext) -> None:
    """One track's interval into its cloud: files, row and local-3D quality flag, in one transaction."""
    track_id = TrackPartParams.model_validate(ctx.params).track_id
    with session_scope(write=False) as session:
        track = session.get(Track, track_id)
        rows = list(session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == track_id)
                                 .order_by(TrackFrameRow.frame)).all())
    if track is None:
        ctx.progress(1.0, f"track {track_id} is gone (tracked again); nothing to reconstruct")
        return
    engine = load_engine("depth", ctx.settings)
    ctx.set_engine(engine.name, str(engine.version))
    ctx.progress(0.0, f"track {track_id}: decoding its interval")
    frames, masks, rep, indices = local3d_inputs(ctx.video_path(), frame_boxes(rows), track.representative_frame,
                                                 ctx.settings.local3d_max_frames)
    ctx.progress(0.3, f"track {track_id}: reconstructing {len(frames)} frames")
    K = default_intrinsics(track.source_width, track.source_height)
    cloud = reconstruct_track(frames, masks, K, engine, rep, indices)
    ctx.check_cancel()
    ply, viser = write_cloud_dir(cloud, ctx.artifacts() / "local3d" / f"track_{track_id}")
    summary = cloud.summary()
    with session_scope() as session:
        row = session.get(Track, track_id)
        if row is None:
            return
        session.exec(delete(LocalCloudRow).where(LocalCloudRow.track_id == track_id))
        session.add(LocalCloudRow(
            track_id=track_id, procedure_id=ctx.procedure_id, job_id=ctx.parent_id or ctx.job_id,
            ply_file=str(ply.relative_to(ctx.settings.data_dir)),
            viser_file=str(viser.relative_to(ctx.settings.data_dir)), point_count=cloud.point_count,
            extent=float(cloud.extent), score=float(cloud.score), feasible=cloud.feasible,
            scale=cloud.scale, summary=summary, engine_name=str(cloud.engine.get("name", engine.name)),
            engine_version=str(cloud.engine.get("version", engine.version))))
        row.quality = quality_with_local3d(row.quality, summary)
        session.add(row)
    ctx.progress(1.0, f"track {track_id}: {cloud.point_count} points")


def join(ctx: StageContext, done: list[Part]) -> None:
    """Each part wrote its own cloud; the stage's job names the engine and the count."""
    engine = next((part for part in done if part.engine_name), None)  # a part with nothing to do names none
    if engine is not None:
        ctx.set_engine(engine.engine_name, engine.engine_version or "")
    ctx.progress(1.0, f"{len(done)} local cloud(s)")


register_part(Stage("local3d.track", run_track, params=TrackPartParams))
register(Stage("local3d", params=Local3dParams, parts=parts, part="local3d.track", join=join))
