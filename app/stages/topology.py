"""Layer 1 stages: `topology` (decode once, map, localize, revisits) and `localize` (a new entry cut,
re-localizing from the stored descriptors). Both replace the procedure's topology as a whole, and the
tracks' node context with it."""

from __future__ import annotations

from dataclasses import replace

from app.engines.load import load_engine
from app.pipeline.topology import TopologyParams, load_descriptors, run_topology
from app.pipeline.topology.recut import recut
from app.stages.base import Followups, Stage, StageContext, StageParams, VideoFrame, frame_problems


class TopologyStageParams(StageParams):
    entry_cut_frame: VideoFrame | None = None  # the end of insertion; None: the median registry index

    def problems(self, frame_count: int | None) -> list[str]:
        return frame_problems("entry_cut_frame", self.entry_cut_frame, frame_count)


class LocalizeParams(StageParams):
    entry_cut_frame: VideoFrame

    def problems(self, frame_count: int | None) -> list[str]:
        return frame_problems("entry_cut_frame", self.entry_cut_frame, frame_count)


def run(ctx: StageContext) -> None:
    params = replace(TopologyParams.from_settings(ctx.settings), stride=ctx.store.facts().stride)
    given = TopologyStageParams.model_validate(ctx.params)
    if given.entry_cut_frame is not None:
        params = replace(params, entry_cut_frame=given.entry_cut_frame)
    descriptor = load_engine("descriptor", ctx.settings)
    ctx.set_engine(descriptor.name, str(descriptor.version))
    with ctx.store.frame_pack() as pack:
        result = run_topology(ctx.store.video_path(), params, descriptor, progress=ctx.progress,
                              cancelled=ctx.cancelled, full_frames=pack)
    ctx.store.save_topology(result, ctx.job_id)


def run_localize(ctx: StageContext) -> None:
    cut_frame = LocalizeParams.model_validate(ctx.params).entry_cut_frame
    doc = ctx.store.topology()
    if doc is None:
        raise FileNotFoundError("no topology run to re-localize: run the topology stage first")
    ctx.progress(0.1, "re-localizing against the new entry map")
    doc = recut(doc, load_descriptors(ctx.store.descriptors_path()), cut_frame)
    ctx.check_cancel()
    ctx.store.replace_topology(doc, ctx.job_id)
    ctx.progress(1.0, f"entry cut at frame {doc['entry_cut']['video_frame']}")


def then_identity(ctx: StageContext) -> Followups:
    """The node component of every pair score depends on the topology: score again."""
    return [("identity", {})] if ctx.store.has_tracks() else []


# Both read ingest's stride; a new cut applies to the topology being built, not to the one it replaces.
STAGE = Stage("topology", run, then_identity, params=TopologyStageParams, whole_video=True, waits_for=("ingest",))
LOCALIZE = Stage("localize", run_localize, then_identity, params=LocalizeParams, whole_video=True,
                 waits_for=("ingest", "topology"))
