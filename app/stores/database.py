"""The server's store: the database rows of one procedure plus its artifact folder, shared by every
worker. Each write is one transaction that replaces what the same stage wrote before."""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from sqlmodel import Session, col, delete, select

from app.core.config import Settings
from app.core.db import session_scope
from app.media.frame_pack import frame_pack_writer, pack_folder
from app.media.frame_source import FrameSource, frames_from
from app.models import (
    CrossLink,
    IdentityPair,
    IdentityRun,
    LesionPrompt,
    LocalCloudRow,
    Procedure,
    ProcedureStatus,
    RegistryFrame,
    RevisitEvent,
    TopologyRun,
    TopoNode,
    Track,
    TrackFrameRow,
    utcnow,
)
from app.pipeline.assemble import FrameBox, quality_with_local3d, write_cloud_dir
from app.pipeline.identity import IdentityParams, PairScore
from app.pipeline.linking import frame_nodes_of, node_context
from app.pipeline.local3d import LocalCloud
from app.pipeline.proposals import Proposal
from app.pipeline.record import config_hash
from app.pipeline.topology import TopologyResult
from app.pipeline.topology.result import DESCRIPTORS, DOCUMENT, read_document
from app.pipeline.tracking import Track as PipelineTrack
from app.pipeline.tracking.prompts import Prompt
from app.pipeline.video import FullFrameSink, VideoInfo
from app.services import artifacts
from app.services import proposals as sightings
from app.services.identity_state import current
from app.stores.base import StoredPrompt, StoredTrack, VideoFacts
from app.stores.database_corrections import CorrectionRows, keyframes_of


class DatabaseStore(CorrectionRows):
    def __init__(self, settings: Settings, procedure_id: int) -> None:
        self.settings, self.procedure_id = settings, procedure_id

    def _procedure(self) -> Procedure:
        with session_scope(write=False) as session:
            procedure = session.get(Procedure, self.procedure_id)
        if procedure is None:
            raise LookupError(f"procedure {self.procedure_id} is gone")
        return procedure

    def _topology_dir(self) -> Path:
        return artifacts.topology_dir(self.settings, self._procedure())

    def _relative(self, path: Path) -> str:
        return str(path.relative_to(self.settings.data_dir))

    def video_path(self) -> Path:
        return self.settings.data_dir / self._procedure().video_file

    # ingest ---------------------------------------------------------------------------------------------

    def save_ingest(self, info: VideoInfo, timestamps: np.ndarray, stride: int) -> None:
        rows = [{"procedure_id": self.procedure_id, "registry_index": r, "video_frame": v,
                 "timestamp_s": float(timestamps[v])} for r, v in enumerate(range(0, info.frame_count, stride))]
        with session_scope() as session:
            procedure = session.get(Procedure, self.procedure_id)
            procedure.fps, procedure.frame_count = info.fps, info.frame_count
            procedure.width, procedure.height, procedure.codec = info.width, info.height, info.codec
            procedure.stride = stride
            procedure.status = ProcedureStatus.ready
            session.exec(delete(RegistryFrame).where(RegistryFrame.procedure_id == self.procedure_id))
            session.bulk_insert_mappings(RegistryFrame, rows)

    def ingest_failed(self) -> None:
        with session_scope() as session:
            session.get(Procedure, self.procedure_id).status = ProcedureStatus.failed

    def facts(self) -> VideoFacts:
        p = self._procedure()
        return VideoFacts(frame_count=p.frame_count, fps=p.fps, width=p.width, height=p.height, stride=p.stride)

    # Layer 1 --------------------------------------------------------------------------------------------

    def topology(self) -> dict[str, Any] | None:
        return read_document(self._topology_dir())

    def _topology_now(self) -> dict[str, Any] | None:
        """The topology, or None while a Layer 1 run swaps its folder in (save_topology removes the old
        one first; that run's transaction then refreshes every track)."""
        try:
            return self.topology()
        except FileNotFoundError:
            return None

    def descriptors_path(self) -> Path:
        return self._topology_dir() / DESCRIPTORS

    def frame_pack(self) -> AbstractContextManager[FullFrameSink | None]:
        """The pack in the procedure's frame cache, unless it is complete already, another worker is
        writing it, or LESIONMAP_FRAME_PACK is off."""
        if not self.settings.frame_pack:
            return nullcontext(None)
        procedure = self._procedure()
        return frame_pack_writer(pack_folder(artifacts.frame_cache(self.settings, procedure)), procedure.stride)

    def save_topology(self, result: TopologyResult, job_id: int | None) -> None:
        final = self._topology_dir()
        staging = final.with_name("topology.partial")
        shutil.rmtree(staging, ignore_errors=True)
        result.save(staging)
        shutil.rmtree(final, ignore_errors=True)
        staging.rename(final)
        self._topology_rows(result.to_json(), job_id, final)

    def replace_topology(self, document: dict[str, Any], job_id: int | None) -> None:
        folder = self._topology_dir()
        tmp = folder / (DOCUMENT + ".partial")
        tmp.write_text(json.dumps(document, separators=(",", ":")))
        tmp.replace(folder / DOCUMENT)
        self._topology_rows(document, job_id, folder)

    def _topology_rows(self, doc: dict[str, Any], job_id: int | None, folder: Path) -> None:
        pid = self.procedure_id
        with session_scope() as session:
            for table in (RevisitEvent, TopoNode, TopologyRun):
                session.exec(delete(table).where(table.procedure_id == pid))
            cut = doc["entry_cut"]
            session.add(TopologyRun(
                procedure_id=pid, job_id=job_id, schema_version=doc["schema"],
                descriptor_name=doc["descriptor"]["name"], descriptor_version=str(doc["descriptor"]["version"]),
                stride=doc["stride"], registry_size=doc["registry"]["size"], node_count=len(doc["nodes"]),
                reject_count=len(doc["rejected"]), entry_cut_frame=cut["video_frame"],
                entry_cut_registry=cut["registry_index"], cut_source=cut["source"],
                adopted_variant=doc["adopted_variant"], params=doc["params"], variant_table=doc["variant_table"],
                artifact_dir=self._relative(folder)))
            session.add_all(TopoNode(procedure_id=pid, node_id=n["id"], first_frame=n["first_frame"],
                                     last_frame=n["last_frame"], view_frames=n["view_frames"],
                                     key_frame=n["view_frames"][len(n["view_frames"]) // 2]) for n in doc["nodes"])
            rows = []
            for name, variant in doc["variants"].items():
                ev = variant["revisit_events"]
                rows.extend({"procedure_id": pid, "variant": name, "video_frame": f, "registry_index": r,
                             "node_id": n, "gap": g}
                            for f, r, n, g in zip(ev["video_frame"], ev["registry_index"], ev["node"], ev["gap"],
                                                  strict=True))
            session.bulk_insert_mappings(RevisitEvent, rows)
            _refresh_node_context(session, pid, doc)

    # Layer 2 --------------------------------------------------------------------------------------------

    def prompts(self, ids: Sequence[int] | None) -> list[StoredPrompt]:
        """The given prompts (tracked again if they were), or every prompt without a track; frame order."""
        with session_scope(write=False) as session:
            query = select(LesionPrompt).where(LesionPrompt.procedure_id == self.procedure_id)
            if ids:
                query = query.where(col(LesionPrompt.id).in_(list(ids)))
            else:
                tracked = select(Track.prompt_id).where(Track.procedure_id == self.procedure_id,
                                                        col(Track.prompt_id).is_not(None))
                query = query.where(col(LesionPrompt.id).not_in(tracked))
            rows = list(session.exec(query.order_by(LesionPrompt.frame)).all())
        return [StoredPrompt(r.id, Prompt(frame=r.frame, box=(r.x0, r.y0, r.x1, r.y1), label=r.label, source=r.source))
                for r in rows]

    def _kept(self, key: int) -> Path:
        """Where a part leaves its track for the join: the data dir is shared by every worker."""
        return artifacts.kept_tracks_dir(self.settings, self._procedure()) / f"job_{key}.json.zst"

    def keep_track(self, key: int, prompt_id: int, track: PipelineTrack) -> None:
        with session_scope(write=False) as session:
            prompt = session.get(LesionPrompt, prompt_id)
        if prompt is None or prompt.procedure_id != self.procedure_id:
            raise ValueError(f"prompt {prompt_id} is gone")
        # Node context is derived when the track is saved (save_tracks), from the topology of that moment.
        columns = _track_row(self.procedure_id, prompt_id, track).model_dump(
            mode="json", exclude={"id", "created_at", "job_id", "nodes"})
        frames = [_frame_row(f.to_json(), f.mask_rle, f.origin) for f in track.frames]
        path = self._kept(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial")
        partial.write_bytes(zstandard.ZstdCompressor(level=3).compress(
            json.dumps({"track": columns, "frames": frames}, separators=(",", ":")).encode()))
        partial.replace(path)

    def save_tracks(self, keys: Sequence[int], job_id: int | None) -> int:
        """Every kept track in one transaction, replacing the prompts' earlier tracks (and what was
        derived from them), with its node context from the topology saved now. A prompt deleted while
        it was tracked is skipped."""
        unpack = zstandard.ZstdDecompressor()
        results = [json.loads(unpack.decompress(self._kept(key).read_bytes())) for key in keys]
        with session_scope() as session:
            prompt_ids = [r["track"]["prompt_id"] for r in results]
            alive = set(session.exec(select(LesionPrompt.id).where(col(LesionPrompt.id).in_(prompt_ids))).all())
            # Read under the write lock (taken by the statement above): a Layer 1 saved beside this either
            # has its files in place already, or its transaction comes after this one and refreshes these
            # tracks (_topology_rows). Either way no track keeps a context older than the topology.
            frame_nodes = frame_nodes_of(self._topology_now())
            session.exec(delete(Track).where(col(Track.prompt_id).in_(prompt_ids)))
            for result in results:
                if result["track"]["prompt_id"] not in alive:
                    continue
                visible = [f["frame"] for f in result["frames"] if not f["outside"]]
                row = Track(**{**result["track"], "nodes": node_context(frame_nodes, visible)}, job_id=job_id)
                session.add(row)
                session.flush()
                session.bulk_insert_mappings(TrackFrameRow, [{"track_id": row.id, **f} for f in result["frames"]])
        return len(alive)

    def drop_kept(self, keys: Sequence[int]) -> None:
        for key in keys:
            self._kept(key).unlink(missing_ok=True)

    def track_ids_of_job(self, job_id: int) -> list[int]:
        with session_scope(write=False) as session:
            return list(session.exec(select(Track.id).where(Track.job_id == job_id).order_by(Track.id)).all())

    def tracks(self, ids: Sequence[int] | None = None) -> list[StoredTrack]:
        """The procedure's tracks with tracked frames (those of `ids`, where given), in id order."""
        with session_scope(write=False) as session:
            query = select(Track).where(Track.procedure_id == self.procedure_id, col(Track.tracked_frames) > 0)
            if ids is not None:
                query = query.where(col(Track.id).in_(list(ids)))
            out = []
            for track in session.exec(query.order_by(Track.id)).all():
                rows = session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == track.id)
                                    .order_by(TrackFrameRow.frame)).all()
                out.append(StoredTrack(track.id, track.representative_frame,
                                       (track.source_width, track.source_height),
                                       [FrameBox(r.frame, (r.x0, r.y0, r.x1, r.y1), r.outside, r.mask_rle)
                                        for r in rows]))
        return out

    def has_tracks(self) -> bool:
        with session_scope(write=False) as session:
            return session.exec(select(Track.id).where(Track.procedure_id == self.procedure_id)).first() is not None

    # Layer 3 --------------------------------------------------------------------------------------------

    def save_cloud(self, track_id: int, cloud: LocalCloud, engine: dict[str, str], job_id: int | None) -> bool:
        """The track's cloud files, row and local-3D quality flag; False where the track is gone."""
        ply, viser = write_cloud_dir(cloud, artifacts.cloud_dir(self.settings, self._procedure(), track_id))
        summary = cloud.summary()
        with session_scope() as session:
            row = session.get(Track, track_id)
            if row is None:
                return False
            session.exec(delete(LocalCloudRow).where(LocalCloudRow.track_id == track_id))
            session.add(LocalCloudRow(
                track_id=track_id, procedure_id=self.procedure_id, job_id=job_id,
                ply_file=self._relative(ply), viser_file=self._relative(viser), point_count=cloud.point_count,
                extent=float(cloud.extent), score=float(cloud.score), feasible=cloud.feasible,
                scale=cloud.scale, summary=summary, engine_name=str(cloud.engine.get("name", engine["name"])),
                engine_version=str(cloud.engine.get("version", engine["version"]))))
            row.quality = quality_with_local3d(row.quality, summary)
            session.add(row)
        return True

    # Layer 4 --------------------------------------------------------------------------------------------

    def save_identity(self, params: IdentityParams, engine: dict[str, Any], track_ids: Sequence[int],
                      pairs: Sequence[PairScore], job_id: int | None) -> None:
        with session_scope() as session:
            session.exec(delete(IdentityPair).where(IdentityPair.procedure_id == self.procedure_id))
            session.exec(delete(IdentityRun).where(IdentityRun.procedure_id == self.procedure_id))
            session.add(IdentityRun(procedure_id=self.procedure_id, job_id=job_id, params=params.to_dict(),
                                    engine=engine, track_ids=list(track_ids)))
            session.add_all(IdentityPair(procedure_id=self.procedure_id, **p.to_dict()) for p in pairs)

    # other sightings ------------------------------------------------------------------------------------

    def dismissed_frames(self, track_id: int) -> list[int]:
        with session_scope(write=False) as session:
            return sightings.dismissed_frames(session, track_id)

    def frame_source(self) -> AbstractContextManager[FrameSource]:
        procedure = self._procedure()
        return frames_from(self.settings.data_dir / procedure.video_file,
                           pack_folder(artifacts.frame_cache(self.settings, procedure)), procedure.stride)

    def save_proposals(self, track_id: int, proposals: Sequence[Proposal], params: dict[str, Any],
                       engine: dict[str, str], job_id: int | None) -> None:
        with session_scope() as session:
            sightings.save(session, self.procedure_id, track_id, proposals, engine, job_id)

    def save_cross_link(self, earlier_id: int, document: dict[str, Any], job_id: int | None) -> None:
        with session_scope() as session:
            row = session.exec(select(CrossLink).where(CrossLink.earlier_id == earlier_id,
                                                       CrossLink.later_id == self.procedure_id)).first()
            row = row or CrossLink(earlier_id=earlier_id, later_id=self.procedure_id)
            row.result, row.job_id, row.created_at = document, job_id, utcnow()
            session.add(row)

    # evaluation -----------------------------------------------------------------------------------------

    def documents(self) -> dict[str, dict[str, Any] | None]:
        """The procedure as the run-directory documents the evaluation reads."""
        procedure = self._procedure()
        snapshot = self.settings.snapshot()
        with session_scope(write=False) as session:
            tracks, _ = tracks_of(session, self.procedure_id)
            clouds = [{"track_id": c.track_id, **c.summary, "ply": c.ply_file, "viser": c.viser_file}
                      for c in session.exec(select(LocalCloudRow)
                                            .where(LocalCloudRow.procedure_id == self.procedure_id)).all()]
            state = current(session, self.procedure_id, self.settings)
        return {"config": {"settings": snapshot, "hash": config_hash(snapshot)},
                "ingest": procedure_facts(procedure), "topology": self.topology(),
                "tracks": {"stride": procedure.stride, "tracks": tracks}, "local3d": {"clouds": clouds},
                "identity": {"params": state.params.to_dict(), "pairs": [p.to_dict() for p in state.pairs],
                             "lesions": [lesion.to_dict() for lesion in state.clustering.lesions]}}


def tracks_of(session: Session, procedure_id: int) -> tuple[list[dict[str, Any]], dict[int, TrackFrameRow]]:
    tracks, rep_rows = [], {}
    accepted = sightings.accepted_by_prompt(session, procedure_id)
    for track in session.exec(select(Track).where(Track.procedure_id == procedure_id).order_by(Track.id)).all():
        rows = session.exec(select(TrackFrameRow).where(TrackFrameRow.track_id == track.id)
                            .order_by(TrackFrameRow.frame)).all()
        prompt = session.get(LesionPrompt, track.prompt_id) if track.prompt_id else None
        tracks.append({
            "id": track.id,
            "prompt": None if prompt is None else {
                "id": prompt.id, "frame": prompt.frame, "box": [prompt.x0, prompt.y0, prompt.x1, prompt.y1],
                "label": prompt.label, "source": prompt.source,
                # only where an accepted proposal made it: a run of `analyze` accepts none, and its record
                # and the server's of the same inputs are the same
                **({"proposal": accepted[prompt.id]} if prompt.id in accepted else {})},
            "frames": [{"frame": r.frame, "box": [r.x0, r.y0, r.x1, r.y1], "score": r.score, "outside": r.outside,
                        "origin": r.origin} for r in rows],
            "keyframes": keyframes_of(session, track.id),
            "first": track.first_frame, "representative": track.representative_frame, "last": track.last_frame,
            "quality": track.quality, "nodes": track.nodes,
            "engine": {"name": track.engine_name, "version": track.engine_version},
        })
        rep = next((r for r in rows if r.frame == track.representative_frame), None)
        if rep is not None:
            rep_rows[track.id] = rep
    return tracks, rep_rows


def procedure_facts(procedure: Procedure) -> dict[str, Any]:
    return {"name": procedure.name, "video_sha256": procedure.sha256, "fps": procedure.fps,
            "frames": procedure.frame_count, "stride": procedure.stride, "width": procedure.width,
            "height": procedure.height, "duration_s": round(procedure.frame_count / procedure.fps, 3)}


def _track_row(procedure_id: int, prompt_id: int | None, track: PipelineTrack) -> Track:
    return Track(
        procedure_id=procedure_id, prompt_id=prompt_id, first_frame=track.first,
        representative_frame=track.representative, last_frame=track.last, tracked_frames=len(track.tracked),
        stride=track.stride, source_width=track.source_size[0], source_height=track.source_size[1],
        work_width=track.work_size[0], work_height=track.work_size[1], quality=track.quality, nodes=track.nodes,
        ended=track.ended, engine_name=str(track.engine.get("name", "")),
        engine_version=str(track.engine.get("version", "")))


def _frame_row(frame: dict[str, Any], mask_rle: dict | None, origin: str) -> dict[str, Any]:
    """A TrackFrameRow's columns from a frame as tracks.json holds it (TrackFrame.to_json's rounding), so
    that Layers 3 and 4 read the same boxes from either store."""
    x0, y0, x1, y1 = frame["box"]
    return {"frame": frame["frame"], "x0": x0, "y0": y0, "x1": x1, "y1": y1, "score": frame["score"],
            "outside": frame["outside"], "mask_rle": mask_rle, "origin": origin}


def _refresh_node_context(session: Session, procedure_id: int, doc: dict[str, Any]) -> None:
    """Every track's node context from the topology being saved (tracks saved later derive theirs when
    they are saved: save_tracks)."""
    frame_nodes = frame_nodes_of(doc)
    for track in session.exec(select(Track).where(Track.procedure_id == procedure_id)).all():
        frames = session.exec(select(TrackFrameRow.frame).where(TrackFrameRow.track_id == track.id,
                                                                TrackFrameRow.outside == False)).all()  # noqa: E712
        track.nodes = node_context(frame_nodes, list(frames))
        session.add(track)
