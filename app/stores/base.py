"""The contract every stage is written against: where a procedure's inputs come from and where each
layer's outputs go. Two stores keep it: the database plus artifact folder (the server's workers) and
a run directory (`lesionmap analyze`). A stage never names a table, a file or a folder itself."""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from app.media.frame_source import FrameSource
from app.pipeline.assemble import FrameBox
from app.pipeline.identity import IdentityParams, PairScore
from app.pipeline.local3d import LocalCloud
from app.pipeline.proposals import Proposal
from app.pipeline.topology import TopologyResult
from app.pipeline.tracking import Track
from app.pipeline.tracking.prompts import Prompt
from app.pipeline.video import FullFrameSink, VideoInfo


@dataclass(frozen=True)
class VideoFacts:
    """What ingest found out about the procedure's video."""

    frame_count: int
    fps: float
    width: int
    height: int
    stride: int


@dataclass(frozen=True)
class StoredPrompt:
    id: int
    prompt: Prompt


@dataclass(frozen=True)
class StoredTrack:
    """A track as Layers 3 and 4 read it: its frames (boxes, visibility, masks) and representative."""

    id: int
    representative: int | None
    source_size: tuple[int, int]  # (width, height)
    frames: list[FrameBox]


class RunStore(Protocol):
    """One procedure's inputs and layer outputs. Every write replaces what the same stage wrote
    before, so a re-run is idempotent."""

    def video_path(self) -> Path: ...

    # ingest
    def save_ingest(self, info: VideoInfo, timestamps: np.ndarray, stride: int) -> None: ...
    def ingest_failed(self) -> None: ...
    def facts(self) -> VideoFacts: ...

    # Layer 1
    def topology(self) -> dict[str, Any] | None: ...
    def descriptors_path(self) -> Path: ...
    def save_topology(self, result: TopologyResult, job_id: int | None) -> None: ...
    def replace_topology(self, document: dict[str, Any], job_id: int | None) -> None: ...
    # Where Layer 1's decode leaves each registry frame at source size for the viewer (the frame
    # pack), or None when nothing should be written.
    def frame_pack(self) -> AbstractContextManager[FullFrameSink | None]: ...

    # Layer 2: a part keeps its track until the join saves every part's at once
    def prompts(self, ids: Sequence[int] | None) -> list[StoredPrompt]: ...
    def keep_track(self, key: int, prompt_id: int, track: Track) -> None: ...
    def save_tracks(self, keys: Sequence[int], job_id: int | None) -> int: ...
    def drop_kept(self, keys: Sequence[int]) -> None: ...
    def track_ids_of_job(self, job_id: int | None) -> list[int]: ...
    def tracks(self, ids: Sequence[int] | None = None) -> list[StoredTrack]: ...
    def has_tracks(self) -> bool: ...

    # Layer 3
    def save_cloud(self, track_id: int, cloud: LocalCloud, engine: dict[str, str], job_id: int | None) -> bool: ...

    # Layer 4
    def save_identity(self, params: IdentityParams, engine: dict[str, Any], track_ids: Sequence[int],
                      pairs: Sequence[PairScore], job_id: int | None) -> None: ...

    # other sightings of a track's lesion: video frames a physician dismissed for it (never proposed
    # again), and the search's proposals, replacing the track's undecided ones
    def dismissed_frames(self, track_id: int) -> list[int]: ...
    # (video frame, RGB at source size) for any asked frames on the registry grid, in any order
    def frame_source(self) -> AbstractContextManager[FrameSource]: ...
    def save_proposals(self, track_id: int, proposals: Sequence[Proposal], params: dict[str, Any],
                       engine: dict[str, str], job_id: int | None) -> None: ...

    # across examinations: this (later) procedure linked to an earlier one (app/pipeline/cross_exam.py)
    def save_cross_link(self, earlier_id: int, document: dict[str, Any], job_id: int | None) -> None: ...

    # what the evaluation reads: the run-directory documents (config, ingest, topology, tracks, local3d, identity)
    def documents(self) -> dict[str, dict[str, Any] | None]: ...
