"""Layer 3 stage: reconstruct each track's interval (subsampled to a cap, with its masks) into one
point cloud in the representative camera; write PLY + .viser, and fill the track's local-3D flag."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
from sqlmodel import col, delete, select

from app.db import session_scope
from app.engines.load import load_engine
from app.models import LocalCloudRow, Track, TrackFrameRow
from app.pipeline.geometry import LocalCloud, default_intrinsics, reconstruct_track, subsample_interval
from app.pipeline.masks import rle_decode
from app.pipeline.tracking import VideoFrames
from app.workers.context import StageContext
from app.workers.stages import Stage, register


def _inputs(ctx: StageContext, track: Track, rows: list[TrackFrameRow]):
    """The subsampled frames (source size), their masks (upsampled) and the representative's position."""
    tracked = [r for r in rows if not r.outside]
    positions = list(range(len(tracked)))
    rep = next((i for i, r in enumerate(tracked) if r.frame == track.representative_frame), len(tracked) // 2)
    picks = subsample_interval(0, len(positions) - 1, ctx.settings.local3d_max_frames, keep=(rep,))
    chosen = [tracked[i] for i in picks]
    wanted = {r.frame for r in chosen}
    size = (track.source_width, track.source_height)
    with VideoFrames(ctx.video_path()) as video:
        decoded = {i: rgb for i, rgb in video.frames(chosen[0].frame, chosen[-1].frame + 1) if i in wanted}
    frames = [decoded[r.frame] for r in chosen]
    masks = [None if r.mask_rle is None else
             cv2.resize(rle_decode(r.mask_rle).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
             for r in chosen]
    return frames, masks, picks.index(rep), [r.frame for r in chosen]


def _write(cloud: LocalCloud, out: Path) -> tuple[Path, Path]:
    staging = out.with_name(out.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    cloud.write_ply(staging / "cloud.ply")
    cloud.write_viser(staging / "cloud.viser")
    shutil.rmtree(out, ignore_errors=True)
    staging.rename(out)
    return out / "cloud.ply", out / "cloud.viser"


def run(ctx: StageContext) -> None:
    with session_scope(write=False) as session:
        query = select(Track).where(Track.procedure_id == ctx.procedure_id, col(Track.tracked_frames) > 0)
        if ctx.params.get("track_ids"):
            query = query.where(col(Track.id).in_([int(i) for i in ctx.params["track_ids"]]))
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
        frames, masks, rep, indices = _inputs(ctx, track, rows)
        ctx.progress((i + 0.3) / len(tracks), f"track {track.id}: reconstructing {len(frames)} frames")
        K = default_intrinsics(track.source_width, track.source_height)
        cloud = reconstruct_track(frames, masks, K, engine, rep, indices)
        ctx.check_cancel()
        ply, viser = _write(cloud, root / f"track_{track.id}")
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
            quality = dict(row.quality)
            quality["local3d"] = {k: summary[k] for k in ("feasible", "score", "extent", "point_count")}
            flags = [f for f in quality.get("flags", []) if f != "local3d"]
            quality["flags"] = flags + ([] if cloud.feasible else ["local3d"])
            row.quality = quality
            session.add(row)
    ctx.progress(1.0, f"{len(tracks)} local cloud(s)")


register(Stage("local3d", run))
