"""Layer 4 stage: score every pair of tracks (appearance of first / representative / last views,
node co-assignment from Layer 1's localization, temporal separation) and store the proposals."""

from __future__ import annotations

import cv2
import numpy as np
from sqlmodel import delete, select

from app.db import session_scope
from app.engines.load import load_engine
from app.models import IdentityPair, IdentityRun, Track, TrackFrameRow
from app.pipeline.identity import (
    IdentityParams,
    TrackInput,
    combine_assignments,
    make_view,
    nodes_for_frames,
    score_tracks,
)
from app.pipeline.masks import rle_decode
from app.pipeline.tracking import VideoFrames
from app.workers.context import StageContext
from app.workers.stages import Stage, register
from app.workers.stages.topology import DOC, read_document, topology_dir


def registry_nodes(ctx: StageContext) -> np.ndarray | None:
    """One Layer 1 node per registry frame: localization where localized, else entry-map membership."""
    from app.pipeline.linking import FrameNodes

    path = topology_dir(ctx)
    if not (path / DOC).is_file():
        return None
    doc = read_document(path)
    fn = FrameNodes.from_topology(doc)
    cut = doc["entry_cut"]["registry_index"]
    entry = [n["id"] for n in doc["nodes"] if n["first_registry"] < cut]
    return combine_assignments(fn.mapping, fn.localized, (max(entry) + 1) if entry else 0)


def _view_frames(rows: list[TrackFrameRow], track: Track) -> list[tuple[TrackFrameRow, str]]:
    tracked = [r for r in rows if not r.outside]
    picks = {"first": tracked[0], "last": tracked[-1]}
    picks["representative"] = next((r for r in tracked if r.frame == track.representative_frame),
                                   tracked[len(tracked) // 2])
    seen, out = set(), []
    for role in ("representative", "first", "last"):
        if picks[role].frame not in seen:
            seen.add(picks[role].frame)
            out.append((picks[role], role))
    return out


def track_inputs(ctx: StageContext, tracks: list[Track], nodes: np.ndarray | None, stride: int) -> list[TrackInput]:
    with session_scope(write=False) as session:
        rows = {t.id: list(session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == t.id)
                                        .order_by(TrackFrameRow.frame)).all()) for t in tracks}
    inputs = []
    with VideoFrames(ctx.video_path()) as video:
        for i, track in enumerate(tracks):
            ctx.progress(0.5 * i / len(tracks), f"cutting views of track {track.id}")
            views = []
            for row, role in _view_frames(rows[track.id], track):
                rgb = next(iter(video.frames(row.frame, row.frame + 1)))[1]
                mask = None
                if row.mask_rle is not None:
                    mask = cv2.resize(rle_decode(row.mask_rle).astype(np.uint8), (rgb.shape[1], rgb.shape[0]),
                                      interpolation=cv2.INTER_NEAREST) > 0
                views.append(make_view(rgb, row.frame, (row.x0, row.y0, row.x1, row.y1), mask, role))
            frames = np.array([r.frame for r in rows[track.id]], np.int64)
            inputs.append(TrackInput(
                track_id=track.id, frames=frames, outside=np.array([r.outside for r in rows[track.id]]),
                views=views, nodes=None if nodes is None else nodes_for_frames(frames, nodes, stride),
                boxes=np.array([[r.x0, r.y0, r.x1, r.y1] for r in rows[track.id]], np.float64)))
    return inputs


def run(ctx: StageContext) -> None:
    with session_scope(write=False) as session:
        tracks = list(session.exec(select(Track).where(Track.procedure_id == ctx.procedure_id,
                                                       Track.tracked_frames > 0).order_by(Track.id)).all())
    procedure = ctx.procedure()
    params = IdentityParams.from_settings(ctx.settings)
    embedder = load_engine("embedder", ctx.settings)
    ctx.set_engine(embedder.name, str(embedder.version))
    pairs = []
    if len(tracks) >= 2:
        inputs = track_inputs(ctx, tracks, registry_nodes(ctx), procedure.stride)
        ctx.progress(0.5, f"scoring {len(tracks) * (len(tracks) - 1) // 2} pairs")
        verifier = embedder if hasattr(embedder, "features") and hasattr(embedder, "inliers") else None
        pairs = score_tracks(inputs, embedder, params, verifier, stride=procedure.stride, fps=procedure.fps)
    ctx.check_cancel()
    with session_scope() as session:
        session.exec(delete(IdentityPair).where(IdentityPair.procedure_id == ctx.procedure_id))
        session.exec(delete(IdentityRun).where(IdentityRun.procedure_id == ctx.procedure_id))
        session.add(IdentityRun(procedure_id=ctx.procedure_id, job_id=ctx.job_id, params=params.to_dict(),
                                engine=embedder.info(), track_ids=[t.id for t in tracks]))
        session.add_all(IdentityPair(procedure_id=ctx.procedure_id, **{k: v for k, v in p.to_dict().items()})
                        for p in pairs)
    counts = {k: sum(p.proposal == k for p in pairs) for k in ("auto-merge", "review", "reject")}
    ctx.progress(1.0, f"{len(pairs)} pairs: " + ", ".join(f"{v} {k}" for k, v in counts.items()))


register(Stage("identity", run))
