"""`lesionmap analyze`'s store: one run directory, no database. Each layer's document is written as
soon as its stage saves it, so an interrupted run leaves what it finished (docs/*-format.md):

    config.json  ingest.json  topology.json descriptors.npz fov_mask.npz  tracks.json masks/track_N.json
    local3d.json local3d/track_N/  identity.json  proposals.json (`analyze --propose`)
    (record.json validation.json images/: `analyze`)

Track ids are 1, 2, … in the order the tracking stage saves them (prompt frame order)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from app.core.config import Settings
from app.core.hashing import sha256_of
from app.media.frame_source import FrameSource, frames_from
from app.pipeline.assemble import FrameBox, quality_with_local3d, write_cloud_dir
from app.pipeline.identity import IdentityParams, PairScore, apply_decisions
from app.pipeline.linking import FrameNodes, frame_nodes_of, node_context
from app.pipeline.local3d import LocalCloud
from app.pipeline.proposals import Proposal
from app.pipeline.record import config_hash
from app.pipeline.topology import TopologyResult
from app.pipeline.topology.result import DESCRIPTORS, DOCUMENT, read_document
from app.pipeline.tracking import Track
from app.pipeline.tracking.prompts import Prompt
from app.pipeline.video import FullFrameSink, VideoInfo
from app.stores.base import StoredPrompt, StoredTrack, VideoFacts
from app.stores.run_dir_corrections import RunDirCorrections

NAMES = ("config", "ingest", "topology", "tracks", "local3d", "identity", "proposals")


def _write(path: Path, doc: Any) -> None:
    path.write_text(json.dumps(doc, indent=1, sort_keys=False))


def _read(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _node_context(frame_nodes: FrameNodes | None, track: dict[str, Any]) -> dict[str, Any]:
    return node_context(frame_nodes, [f["frame"] for f in track["frames"] if not f["outside"]])


class RunDirStore(RunDirCorrections):
    """A run of `video` into the folder `out`. Opened with `settings`, the run writes its config first
    (the snapshot and its hash), so that one config file reproduces it; opened without, it only reads
    a finished run (the evaluation)."""

    def __init__(self, out: Path, video: Path | None = None, settings: Settings | None = None) -> None:
        self.out, self.video = Path(out), video
        self.timestamps: np.ndarray | None = None
        self._prompts: list[StoredPrompt] = []
        self._kept: dict[int, tuple[int, Track]] = {}
        self._tracks: list[dict[str, Any]] = []
        self._masks: dict[int, dict[str, Any]] = {}
        self._prompt_of: dict[int, int] = {}  # track id -> prompt id
        self._job_of: dict[int, int | None] = {}  # track id -> the stage run that saved it
        self._clouds: list[dict[str, Any]] = []
        self._proposals: dict[int, list[dict[str, Any]]] = {}
        self._last_id = 0
        if settings is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            snapshot = settings.snapshot()
            _write(self.out / "config.json", {"settings": snapshot, "hash": config_hash(snapshot)})

    def video_path(self) -> Path:
        if self.video is None:
            raise ValueError(f"{self.out} was opened to read, without its video")
        return self.video

    # ingest ---------------------------------------------------------------------------------------------

    def save_ingest(self, info: VideoInfo, timestamps: np.ndarray, stride: int) -> None:
        video = self.video_path()
        self.timestamps = timestamps
        ingest = {"name": video.name, "video_sha256": sha256_of(video), "fps": info.fps,
                  "frames": info.frame_count, "stride": stride, "width": info.width, "height": info.height,
                  "duration_s": round(info.frame_count / info.fps, 3), "codec": info.codec,
                  "prompts": len(self._prompts)}
        _write(self.out / "ingest.json", ingest)
        # The run's layer documents exist from here on, empty until their stage fills them.
        self._write_tracks()
        _write(self.out / "local3d.json", {"clouds": self._clouds})

    def ingest_failed(self) -> None:
        """Nothing to mark: `analyze` stops with the error."""

    def facts(self) -> VideoFacts:
        doc = self.ingest()
        return VideoFacts(frame_count=doc["frames"], fps=doc["fps"], width=doc["width"], height=doc["height"],
                          stride=doc["stride"])

    def ingest(self) -> dict[str, Any]:
        doc = _read(self.out / "ingest.json")
        if doc is None:
            raise FileNotFoundError(f"{self.out} holds no ingest.json: run ingest first")
        return doc

    def add_prompts(self, prompts: Sequence[Prompt]) -> None:
        """More prompts for the run (ids 1, 2, … in the given order), counted in ingest.json."""
        self._prompts += [StoredPrompt(i, p) for i, p in enumerate(prompts, start=len(self._prompts) + 1)]
        if (self.out / "ingest.json").is_file():
            _write(self.out / "ingest.json", {**self.ingest(), "prompts": len(self._prompts)})

    # Layer 1 --------------------------------------------------------------------------------------------

    def topology(self) -> dict[str, Any] | None:
        return read_document(self.out)

    def descriptors_path(self) -> Path:
        return self.out / DESCRIPTORS

    def frame_pack(self) -> AbstractContextManager[FullFrameSink | None]:
        """None: a run directory has no viewer to serve frames to, and a pack is ~60 kB a registry frame."""
        return nullcontext(None)

    def save_topology(self, result: TopologyResult, job_id: int | None) -> None:
        result.save(self.out)
        self._refresh_node_context(result.to_json())

    def replace_topology(self, document: dict[str, Any], job_id: int | None) -> None:
        (self.out / DOCUMENT).write_text(json.dumps(document, separators=(",", ":")))
        self._refresh_node_context(document)

    def _refresh_node_context(self, doc: dict[str, Any]) -> None:
        if not self._tracks:
            return
        frame_nodes = frame_nodes_of(doc)
        for track in self._tracks:
            track["nodes"] = _node_context(frame_nodes, track)
        self._write_tracks()

    # Layer 2 --------------------------------------------------------------------------------------------

    def prompts(self, ids: Sequence[int] | None) -> list[StoredPrompt]:
        tracked = set(self._prompt_of.values())
        chosen = [p for p in self._prompts if (p.id in ids if ids else p.id not in tracked)]
        return sorted(chosen, key=lambda p: p.prompt.frame)

    def keep_track(self, key: int, prompt_id: int, track: Track) -> None:
        self._kept[key] = (prompt_id, track)

    def save_tracks(self, keys: Sequence[int], job_id: int | None) -> int:
        """The kept tracks, each replacing its prompt's earlier track (and that track's cloud), under a
        new id, with its node context from the topology saved now, as the database does."""
        (self.out / "masks").mkdir(exist_ok=True)
        frame_nodes = frame_nodes_of(self.topology())
        for key in keys:
            prompt_id, track = self._kept[key]
            self._forget([t for t, p in self._prompt_of.items() if p == prompt_id])
            self._last_id += 1
            track_id = self._last_id  # never an id a forgotten track had
            doc = track.to_json(track_id)
            doc["nodes"] = _node_context(frame_nodes, doc)
            self._tracks.append(doc)
            self._prompt_of[track_id], self._job_of[track_id] = prompt_id, job_id
            self._masks[track_id] = track.masks_json()
            _write(self.out / "masks" / f"track_{track_id}.json", self._masks[track_id])
        self._write_tracks()
        return len(keys)

    def _forget(self, track_ids: list[int]) -> None:
        for track_id in track_ids:
            self._tracks = [t for t in self._tracks if t["id"] != track_id]
            self._clouds = [c for c in self._clouds if c["track_id"] != track_id]
            for table in (self._prompt_of, self._job_of, self._masks):
                table.pop(track_id, None)
            (self.out / "masks" / f"track_{track_id}.json").unlink(missing_ok=True)
        if track_ids:
            _write(self.out / "local3d.json", {"clouds": self._clouds})

    def track_ids_of_job(self, job_id: int | None) -> list[int]:
        return [t for t, job in self._job_of.items() if job == job_id]

    def drop_kept(self, keys: Sequence[int]) -> None:
        for key in keys:
            self._kept.pop(key, None)

    def _write_tracks(self) -> None:
        stride = self.ingest()["stride"]
        _write(self.out / "tracks.json", {"stride": stride, "tracks": self._tracks})

    def _frame_boxes(self, doc: dict[str, Any]) -> list[FrameBox]:
        masks = self._masks[doc["id"]]["frames"]
        return [FrameBox(f["frame"], tuple(f["box"]), f["outside"], masks.get(str(f["frame"]))) for f in doc["frames"]]

    def tracks(self, ids: Sequence[int] | None = None) -> list[StoredTrack]:
        return [StoredTrack(d["id"], d["representative"], tuple(d["source_size"]), self._frame_boxes(d))
                for d in self._tracks if d["first"] is not None and (ids is None or d["id"] in ids)]

    def has_tracks(self) -> bool:
        return bool(self._tracks)

    # Layer 3 --------------------------------------------------------------------------------------------

    def save_cloud(self, track_id: int, cloud: LocalCloud, engine: dict[str, str], job_id: int | None) -> bool:
        ply, viser = write_cloud_dir(cloud, self.out / "local3d" / f"track_{track_id}")
        summary = cloud.summary()
        doc = next(d for d in self._tracks if d["id"] == track_id)
        doc["quality"] = quality_with_local3d(doc["quality"], summary)
        self._clouds = sorted([c for c in self._clouds if c["track_id"] != track_id] + [
            {"track_id": track_id, **summary, "ply": str(ply.relative_to(self.out)),
             "viser": str(viser.relative_to(self.out))}], key=lambda c: c["track_id"])
        self._write_tracks()
        _write(self.out / "local3d.json", {"clouds": self._clouds})
        return True

    # Layer 4 --------------------------------------------------------------------------------------------

    def save_identity(self, params: IdentityParams, engine: dict[str, Any], track_ids: Sequence[int],
                      pairs: Sequence[PairScore], job_id: int | None) -> None:
        clustering, queue = apply_decisions(list(track_ids), list(pairs), params)
        _write(self.out / "identity.json", {
            "params": params.to_dict(), "engine": engine, "pairs": [p.to_dict() for p in pairs],
            "lesions": [les.to_dict() for les in clustering.lesions], "blocked": clustering.blocked,
            "queue": [it.to_dict() for it in queue]})

    # other sightings ------------------------------------------------------------------------------------

    def dismissed_frames(self, track_id: int) -> list[int]:
        return []  # a headless run has no physician to dismiss anything

    def frame_source(self) -> AbstractContextManager[FrameSource]:
        return frames_from(self.video_path(), None, self.facts().stride)  # no pack: see frame_pack

    def save_proposals(self, track_id: int, proposals: Sequence[Proposal], params: dict[str, Any],
                       engine: dict[str, str], job_id: int | None) -> None:
        self._proposals[track_id] = [{"id": f"{track_id}.{rank}", "rank": rank, "status": "pending", **p.to_dict()}
                                     for rank, p in enumerate(proposals, 1)]
        _write(self.out / "proposals.json", {"params": params, "engine": engine, "proposals": [
            p for key in sorted(self._proposals) for p in self._proposals[key]]})

    def save_cross_link(self, earlier_id: int, document: dict[str, Any], job_id: int | None) -> None:
        _write(self.out / f"cross_exam_{earlier_id}.json", {"earlier": earlier_id, **document})

    # reading a run --------------------------------------------------------------------------------------

    def documents(self) -> dict[str, dict[str, Any] | None]:
        return {name: _read(self.out / f"{name}.json") for name in NAMES}

    def masks(self, track_id: int) -> dict[str, Any]:
        return self._masks[track_id]
