"""Layer 4 stage: score every pair of tracks (appearance of views spread over each track, node
co-assignment from Layer 1's localization, temporal separation) and store the proposals."""

from __future__ import annotations

from collections.abc import Callable

from app.engines.base import verifier_of
from app.engines.load import load_engine
from app.pipeline.assemble import identity_input, registry_nodes
from app.pipeline.identity import IdentityParams, TrackInput, score_tracks
from app.pipeline.video import VideoFrames
from app.stages.base import Stage, StageContext
from app.stores.base import RunStore, StoredTrack


def track_inputs(ctx: StageContext, tracks: list[StoredTrack], stride: int) -> list[TrackInput]:
    return store_inputs(ctx.store, tracks, stride,
                        lambda i: ctx.progress(0.5 * i / len(tracks), f"cutting views of track {tracks[i].id}"))


def store_inputs(store: RunStore, tracks: list[StoredTrack], stride: int,
                 progress: Callable[[int], None] | None = None) -> list[TrackInput]:
    """Layer 4's inputs of a store's tracks (their views cut from its video, nodes from its Layer 1)."""
    topology = store.topology()
    nodes = None if topology is None else registry_nodes(topology)
    inputs = []
    with VideoFrames(store.video_path()) as video:
        for i, track in enumerate(tracks):
            if progress is not None:
                progress(i)
            inputs.append(identity_input(video, track.id, track.frames, track.representative, nodes, stride))
    return inputs


def run(ctx: StageContext) -> None:
    tracks = ctx.store.tracks()
    facts = ctx.store.facts()
    params = IdentityParams.from_settings(ctx.settings)
    embedder = load_engine("embedder", ctx.settings)
    ctx.set_engine(embedder.name, str(embedder.version))
    pairs = []
    if len(tracks) >= 2:
        inputs = track_inputs(ctx, tracks, facts.stride)
        ctx.progress(0.5, f"scoring {len(tracks) * (len(tracks) - 1) // 2} pairs")
        pairs = score_tracks(inputs, embedder, params, verifier_of(embedder), stride=facts.stride, fps=facts.fps)
    ctx.check_cancel()
    ctx.store.save_identity(params, embedder.info(), [t.id for t in tracks], pairs, ctx.job_id)
    counts = {k: sum(p.proposal == k for p in pairs) for k in ("auto-merge", "review", "reject")}
    ctx.progress(1.0, f"{len(pairs)} pairs: " + ", ".join(f"{v} {k}" for k, v in counts.items()))


STAGE = Stage("identity", run, waits_for=("ingest", "topology", "localize", "tracking"))
