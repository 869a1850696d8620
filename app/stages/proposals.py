"""The sightings search: for each track, where else its lesion appears (app/pipeline/proposals),
kept as proposals a physician accepts or dismisses. Runs on its own after each tracking run (for the
tracks it saved) and when asked for. A place a physician dismissed is never proposed again; a
proposal never becomes a track without a physician."""

from __future__ import annotations

from pydantic import Field

from app.engines.tracker.nanotrack_scan import LookScanner
from app.media.frame_source import FrameSource
from app.pipeline.assemble import registry_nodes, view_frames
from app.pipeline.identity import TrackInput, make_view, nodes_for_frames
from app.pipeline.proposals import ProposalParams, SearchTrack, search_track
from app.stages.base import MAX_IDS, RowId, Stage, StageContext, StageParams
from app.stores.base import StoredTrack
from app.values import Box

TEMPLATE_VIEWS = 3  # representative, first and last: more templates cost little, but match other lesions too


class ProposalsParams(StageParams):
    # The tracks to search for; none: every track of the procedure.
    track_ids: list[RowId] | None = Field(default=None, max_length=MAX_IDS)


def _covered(tracks: list[StoredTrack]) -> dict[int, list[Box]]:
    out: dict[int, list[Box]] = {}
    for track in tracks:
        for fb in track.frames:
            if not fb.outside:
                out.setdefault(fb.frame, []).append(fb.box)
    return out


def _target(frames: FrameSource, track: StoredTrack, nodes, stride: int) -> SearchTrack | None:
    chosen = view_frames(track.frames, track.representative, TEMPLATE_VIEWS)
    if not chosen:
        return None
    decoded = dict(frames([fb.frame for fb, _ in chosen]))
    chosen = [(fb, role) for fb, role in chosen if fb.frame in decoded]
    if not chosen:
        return None
    index = [f.frame for f in track.frames]
    facts = TrackInput(
        track_id=track.id, frames=index, outside=[f.outside for f in track.frames],
        views=[make_view(decoded[fb.frame], fb.frame, fb.box, None, role) for fb, role in chosen],
        nodes=None if nodes is None else nodes_for_frames(index, nodes, stride),
        boxes=[f.box for f in track.frames])
    return SearchTrack(facts, [(decoded[fb.frame], fb.box) for fb, _ in chosen])


def run(ctx: StageContext) -> None:
    wanted = ProposalsParams.model_validate(ctx.params).track_ids
    tracks = ctx.store.tracks()
    targets = [t for t in tracks if wanted is None or t.id in wanted]
    facts = ctx.store.facts()
    topology = ctx.store.topology()
    nodes = None if topology is None else registry_nodes(topology)
    registry_count = -(-facts.frame_count // facts.stride)
    params = ProposalParams()
    scanner = LookScanner(ctx.settings.nanotrack_dir)
    ctx.set_engine(scanner.name, scanner.version)
    engine = {"name": scanner.name, "version": scanner.version}
    covered = _covered(tracks)
    with ctx.store.frame_source() as frames:
        for i, track in enumerate(targets):
            target = _target(frames, track, nodes, facts.stride)

            def report(done: int, total: int, i: int = i, track_id: int = track.id) -> None:
                ctx.progress((i + done / max(total, 1)) / len(targets), f"track {track_id}: {done} of {total} frames")

            found = [] if target is None else search_track(
                target, frames, scanner, nodes, facts.stride, registry_count, params, covered,
                ctx.store.dismissed_frames(track.id), report)
            ctx.check_cancel()
            ctx.store.save_proposals(track.id, found, params.to_dict(), engine, ctx.job_id)
    ctx.progress(1.0, f"searched {len(targets)} track(s)")


STAGE = Stage("proposals", run, params=ProposalsParams, waits_for=("ingest", "topology", "localize", "tracking"))
