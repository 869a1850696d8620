"""Layer 3 stage: reconstruct each track's interval (subsampled to a cap, with its masks) into one
point cloud in the representative camera; write PLY + .viser, and fill the track's local-3D flag."""

from __future__ import annotations

from pydantic import Field
from sqlmodel import col, delete, select

from app.db import session_scope
from app.engines.load import load_engine
from app.models import LocalCloudRow, Track, TrackFrameRow
from app.pipeline.assemble import FrameBox, local3d_inputs, quality_with_local3d, write_cloud_dir
from app.pipeline.geometry import default_intrinsics, reconstruct_track
from app.workers.context import StageContext
from app.workers.stages import MAX_IDS, RowId, Stage, StageParams, register


class Local3dParams(StageParams):
    # These tracks of the procedure; none: every track with tracked frames.
    track_ids: list[RowId] | None = Field(default=None, max_length=MAX_IDS)


def frame_boxes(rows: list[TrackFrameRow]) -> list[FrameBox]:
    return [FrameBox(r.frame, (r.x0, r.y0, r.x1, r.y1), r.outside, r.mask_rle) for r in rows]


def run(ctx: StageContext) -> None:
    ids = Local3dParams.model_validate(ctx.params).track_ids
    with session_scope(write=False) as session:
        query = select(Track).where(Track.procedure_id == ctx.procedure_id, col(Track.tracked_frames) > 0)
        if ids:
            query = query.where(col(Track.id).in_(ids))
        tracks = list(session.exec(query.order_by(Track.id)).all())
    if not tracks:
        ctx.progress(1.0, "no tracks to reconstruct")
        return
    engine = load_engine("depth", ctx.settings)
    ctx.set_engine(engine.name, str(engine.version))
    root = ctx.artifacts() / "local3d"
    for i, track in enumerate(tracks):
        ctx.progress(i / len(tracks), f"track {track.id} ({i + 1} of {len(tracks)}): decoding its interval")
        with session_scope(write=False) as session:
            rows = list(session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == track.id)
                                     .order_by(TrackFrameRow.frame)).all())
        frames, masks, rep, indices = local3d_inputs(ctx.video_path(), frame_boxes(rows), track.representative_frame,
                                                     ctx.settings.local3d_max_frames)
        ctx.progress((i + 0.3) / len(tracks), f"track {track.id}: reconstructing {len(frames)} frames")
        K = default_intrinsics(track.source_width, track.source_height)
        cloud = reconstruct_track(frames, masks, K, engine, rep, indices)
        ctx.check_cancel()
        ply, viser = write_cloud_dir(cloud, root / f"track_{track.id}")
        summary = cloud.summary()
        with session_scope() as session:
            session.exec(delete(LocalCloudRow).where(LocalCloudRow.track_id == track.id))
            session.add(LocalCloudRow(
                track_id=track.id, procedure_id=ctx.procedure_id, job_id=ctx.job_id,
                ply_file=str(ply.relative_to(ctx.settings.data_dir)),
                viser_file=str(viser.relative_to(ctx.settings.data_dir)), point_count=cloud.point_count,
                extent=float(cloud.extent), score=float(cloud.score), feasible=cloud.feasible,
                scale=cloud.scale, summary=summary, engine_name=str(cloud.engine.get("name", engine.name)),
                engine_version=str(cloud.engine.get("version", engine.version))))
            row = session.get(Track, track.id)
            row.quality = quality_with_local3d(row.quality, summary)
            session.add(row)
    ctx.progress(1.0, f"{len(tracks)} local cloud(s)")


register(Stage("local3d", run, params=Local3dParams))
