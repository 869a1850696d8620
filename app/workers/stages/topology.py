"""Layer 1 stages: `topology` (decode once, map, localize, revisits) and `localize` (a new entry cut,
re-localizing from the stored descriptors). Both replace the procedure's topology in one transaction."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

from sqlmodel import Session, delete, select

from app.core.db import session_scope
from app.engines.load import load_engine
from app.models import RevisitEvent, TopologyRun, TopoNode, Track, TrackFrameRow
from app.pipeline.linking import FrameNodes, node_context
from app.pipeline.topology import TopologyParams, load_descriptors, run_topology
from app.pipeline.topology.recut import recut
from app.workers.context import StageContext
from app.workers.stages import Followups, Stage, StageParams, VideoFrame, frame_problems, register

DOC = "topology.json"


def topology_dir(ctx: StageContext) -> Path:
    return ctx.artifacts() / "topology"


def read_document(path: Path) -> dict[str, Any]:
    return json.loads((path / DOC).read_text())


def write_rows(session: Session, procedure_id: int, job_id: int | None, doc: dict[str, Any],
               artifact_dir: str) -> None:
    for table in (RevisitEvent, TopoNode, TopologyRun):
        session.exec(delete(table).where(table.procedure_id == procedure_id))
    cut = doc["entry_cut"]
    session.add(TopologyRun(
        procedure_id=procedure_id, job_id=job_id, schema_version=doc["schema"],
        descriptor_name=doc["descriptor"]["name"], descriptor_version=str(doc["descriptor"]["version"]),
        stride=doc["stride"], registry_size=doc["registry"]["size"], node_count=len(doc["nodes"]),
        reject_count=len(doc["rejected"]), entry_cut_frame=cut["video_frame"],
        entry_cut_registry=cut["registry_index"], cut_source=cut["source"],
        adopted_variant=doc["adopted_variant"], params=doc["params"], variant_table=doc["variant_table"],
        artifact_dir=artifact_dir))
    session.add_all(TopoNode(procedure_id=procedure_id, node_id=n["id"], first_frame=n["first_frame"],
                             last_frame=n["last_frame"], view_frames=n["view_frames"],
                             key_frame=n["view_frames"][len(n["view_frames"]) // 2]) for n in doc["nodes"])
    rows = []
    for name, variant in doc["variants"].items():
        ev = variant["revisit_events"]
        rows.extend({"procedure_id": procedure_id, "variant": name, "video_frame": f, "registry_index": r,
                     "node_id": n, "gap": g}
                    for f, r, n, g in zip(ev["video_frame"], ev["registry_index"], ev["node"], ev["gap"],
                                          strict=True))
    session.bulk_insert_mappings(RevisitEvent, rows)


class TopologyStageParams(StageParams):
    entry_cut_frame: VideoFrame | None = None  # the end of insertion; None: the median registry index

    def problems(self, frame_count: int | None) -> list[str]:
        return frame_problems("entry_cut_frame", self.entry_cut_frame, frame_count)


class LocalizeParams(StageParams):
    entry_cut_frame: VideoFrame

    def problems(self, frame_count: int | None) -> list[str]:
        return frame_problems("entry_cut_frame", self.entry_cut_frame, frame_count)


def _relative(ctx: StageContext, path: Path) -> str:
    return str(path.relative_to(ctx.settings.data_dir))


def run(ctx: StageContext) -> None:
    procedure = ctx.procedure()
    params = replace(TopologyParams.from_settings(ctx.settings), stride=procedure.stride)
    given = TopologyStageParams.model_validate(ctx.params)
    if given.entry_cut_frame is not None:
        params = replace(params, entry_cut_frame=given.entry_cut_frame)
    descriptor = load_engine("descriptor", ctx.settings)
    ctx.set_engine(descriptor.name, str(descriptor.version))
    result = run_topology(ctx.video_path(), params, descriptor, progress=ctx.progress, cancelled=ctx.cancelled)
    final = topology_dir(ctx)
    staging = final.with_name("topology.partial")
    shutil.rmtree(staging, ignore_errors=True)
    result.save(staging)
    doc = result.to_json()
    shutil.rmtree(final, ignore_errors=True)
    staging.rename(final)
    with session_scope() as session:
        write_rows(session, ctx.procedure_id, ctx.job_id, doc, _relative(ctx, final))
        refresh_node_context(session, ctx.procedure_id, doc)


def run_localize(ctx: StageContext) -> None:
    cut_frame = LocalizeParams.model_validate(ctx.params).entry_cut_frame
    path = topology_dir(ctx)
    if not (path / DOC).is_file():
        raise FileNotFoundError("no topology run to re-localize: run the topology stage first")
    ctx.progress(0.1, "re-localizing against the new entry map")
    doc = recut(read_document(path), load_descriptors(path / "descriptors.npz"), cut_frame)
    ctx.check_cancel()
    tmp = path / (DOC + ".partial")
    tmp.write_text(json.dumps(doc, separators=(",", ":")))
    tmp.replace(path / DOC)
    with session_scope() as session:
        write_rows(session, ctx.procedure_id, ctx.job_id, doc, _relative(ctx, path))
        refresh_node_context(session, ctx.procedure_id, doc)
    ctx.progress(1.0, f"entry cut at frame {doc['entry_cut']['video_frame']}")


def refresh_node_context(session: Session, procedure_id: int, doc: dict[str, Any]) -> None:
    """Tracks keep their node context in step with the topology they were linked to."""
    frame_nodes = FrameNodes.from_topology(doc)
    for track in session.exec(select(Track).where(Track.procedure_id == procedure_id)).all():
        frames = session.exec(select(TrackFrameRow.frame).where(TrackFrameRow.track_id == track.id,
                                                                TrackFrameRow.outside == False)).all()  # noqa: E712
        track.nodes = node_context(frame_nodes, list(frames))
        session.add(track)


def then_identity(ctx: StageContext) -> Followups:
    """The node component of every pair score depends on the topology: score again."""
    with session_scope(write=False) as session:
        has_tracks = session.exec(select(Track.id).where(Track.procedure_id == ctx.procedure_id)).first()
    return [("identity", {})] if has_tracks is not None else []


register(Stage("topology", run, then_identity, params=TopologyStageParams))
register(Stage("localize", run_localize, then_identity, params=LocalizeParams))
