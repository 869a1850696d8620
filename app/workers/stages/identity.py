"""Layer 4 stage: score every pair of tracks (appearance of views spread over each track, node
co-assignment from Layer 1's localization, temporal separation) and store the proposals."""

from __future__ import annotations

import numpy as np
from sqlmodel import delete, select

from app.core.db import session_scope
from app.engines.load import load_engine
from app.models import IdentityPair, IdentityRun, Track, TrackFrameRow
from app.pipeline.assemble import identity_input, registry_nodes
from app.pipeline.identity import IdentityParams, TrackInput, score_tracks
from app.pipeline.video import VideoFrames
from app.workers.context import StageContext
from app.workers.stages import Stage, register
from app.workers.stages.local3d import frame_boxes
from app.workers.stages.topology import DOC, read_document, topology_dir


def track_inputs(ctx: StageContext, tracks: list[Track], nodes: np.ndarray | None, stride: int) -> list[TrackInput]:
    inputs = []
    with VideoFrames(ctx.video_path()) as video:
        for i, track in enumerate(tracks):
            ctx.progress(0.5 * i / len(tracks), f"cutting views of track {track.id}")
            with session_scope(write=False) as session:
                rows = list(session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == track.id)
                                         .order_by(TrackFrameRow.frame)).all())
            inputs.append(identity_input(video, track.id, frame_boxes(rows), track.representative_frame, nodes,
                                         stride))
    return inputs


def _registry_nodes(ctx: StageContext) -> np.ndarray | None:
    path = topology_dir(ctx)
    return registry_nodes(read_document(path)) if (path / DOC).is_file() else None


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
        inputs = track_inputs(ctx, tracks, _registry_nodes(ctx), procedure.stride)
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
