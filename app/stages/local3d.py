"""Layer 3 stage: reconstruct each track's interval (subsampled to a cap, with its masks) into one
point cloud in the representative camera, saved with the track's local-3D flag.
It fans out: one `local3d.track` part per track; each saves its own track's cloud (no part touches
another's)."""

from __future__ import annotations

from pydantic import Field

from app.engines.load import load_engine
from app.pipeline.assemble import local3d_inputs
from app.pipeline.local3d import reconstruct_track
from app.stages.base import MAX_IDS, Part, RowId, Stage, StageContext, StageParams


class Local3dParams(StageParams):
    # These tracks of the procedure; none: every track with tracked frames.
    track_ids: list[RowId] | None = Field(default=None, max_length=MAX_IDS)


class TrackPartParams(StageParams):
    track_id: RowId


def parts(ctx: StageContext) -> list[dict]:
    """One part per track with tracked frames."""
    ids = Local3dParams.model_validate(ctx.params).track_ids
    tracks = ctx.store.tracks(ids or None)
    if not tracks:
        ctx.progress(1.0, "no tracks to reconstruct")
    return [{"track_id": track.id} for track in tracks]


def run_track(ctx: StageContext) -> None:
    """One track's interval into its cloud."""
    track_id = TrackPartParams.model_validate(ctx.params).track_id
    track = next(iter(ctx.store.tracks([track_id])), None)
    if track is None:
        ctx.progress(1.0, f"track {track_id} is gone (tracked again); nothing to reconstruct")
        return
    engine = load_engine("depth", ctx.settings)
    ctx.set_engine(engine.name, str(engine.version))
    ctx.progress(0.0, f"track {track_id}: decoding its interval")
    got = local3d_inputs(ctx.store.video_path(), track.frames, track.representative, ctx.settings.local3d_max_frames,
                         engine.work_width)
    ctx.progress(0.3, f"track {track_id}: reconstructing {len(got.frames)} frames")
    cloud = reconstruct_track(got.frames, got.masks, got.intrinsics, engine, got.rep, got.indices)
    ctx.check_cancel()
    ctx.store.save_cloud(track_id, cloud, {"name": engine.name, "version": str(engine.version)},
                         ctx.parent_id or ctx.job_id)
    ctx.progress(1.0, f"track {track_id}: {cloud.point_count} points")


def join(ctx: StageContext, done: list[Part]) -> None:
    """Each part saved its own cloud; the stage's run names the engine and the count."""
    engine = next((part for part in done if part.engine_name), None)  # a part with nothing to do names none
    if engine is not None:
        ctx.set_engine(engine.engine_name, engine.engine_version or "")
    ctx.progress(1.0, f"{len(done)} local cloud(s)")


PART = Stage("local3d.track", run_track, params=TrackPartParams)
STAGE = Stage("local3d", params=Local3dParams, parts=parts, part=PART.name, join=join)
