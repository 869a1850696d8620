"""Linking one layer's outputs to the next layer's inputs, whichever store the stages read them from:
the frames Layer 3 reconstructs and the views Layer 4 compares, both cut from a track's per-frame
boxes and masks."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from app.pipeline.identity import TrackInput, TrackView, make_view, nodes_for_frames, spread_view_frames
from app.pipeline.local3d import LocalCloud, default_intrinsics, subsample_interval
from app.pipeline.local3d.intrinsics import scale_intrinsics
from app.pipeline.local3d.reconstruct import write_outputs
from app.pipeline.tracking.masks import rle_decode
from app.pipeline.video import VideoFrames

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class FrameBox:
    """One frame of a track: video frame index, source-pixel box, visibility, mask (RLE, work size)."""

    frame: int
    box: Box
    outside: bool
    mask_rle: dict | None


def _mask(fb: FrameBox, size: tuple[int, int]) -> np.ndarray | None:
    if fb.mask_rle is None:
        return None
    return cv2.resize(rle_decode(fb.mask_rle).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0


def _decode(video: VideoFrames, wanted: Sequence[int]) -> dict[int, np.ndarray]:
    """The wanted frames (a track's are spread over one interval), each decoded once."""
    return dict(video.pick(wanted))


# Layer 3's frames are shrunk by area averaging, as the engines shrank source-size frames themselves
# (OpenCV's INTER_AREA), not by the scaler's bilinear default the other stages see: on app.synth at
# 640x576 the bilinear frames gave AbsRel 0.1829 / delta 0.720 against 0.1809 / 0.728 at source size.
LAYER3_INTERPOLATION = "AREA"


@dataclass(frozen=True)
class Local3dInputs:
    """What Layer 3 reconstructs of one track: its chosen frames (RGB, at the engine's working width or
    the source size, whichever is smaller) with their masks at that size, the camera at that size, the
    representative's position among them and their video frame indices."""

    frames: list[np.ndarray]
    masks: list[np.ndarray | None]
    intrinsics: np.ndarray
    rep: int
    indices: list[int]


def local3d_inputs(video_path: Path, frames: Sequence[FrameBox], representative: int | None, cap: int,
                   width: int | None = None) -> Local3dInputs:
    """The track's visible frames subsampled to `cap` (always keeping the representative), decoded at
    `width` (None: source size), with their masks, and default intrinsics scaled to that width."""
    tracked = [f for f in frames if not f.outside]
    if not tracked:
        raise ValueError("the track has no visible frame to reconstruct")
    rep = next((i for i, f in enumerate(tracked) if f.frame == representative), len(tracked) // 2)
    picks = subsample_interval(0, len(tracked) - 1, cap, keep=(rep,))
    chosen = [tracked[i] for i in picks]
    with VideoFrames(video_path, width, LAYER3_INTERPOLATION) as video:
        decoded = _decode(video, [f.frame for f in chosen])
        source = video.source_size
    rgb = [decoded[f.frame] for f in chosen]
    size = (rgb[0].shape[1], rgb[0].shape[0])
    intrinsics = scale_intrinsics(default_intrinsics(*source), size[0] / source[0])
    return Local3dInputs(rgb, [_mask(f, size) for f in chosen], intrinsics, picks.index(rep), [f.frame for f in chosen])


def view_frames(frames: Sequence[FrameBox], representative: int | None, n: int = 8) -> list[tuple[FrameBox, str]]:
    """The visible frames Layer 4 cuts views from: representative, first, last, then the largest box
    in each of equal slices of the track (every view pair is compared; spread views meet the other
    track's viewpoint more often than three do)."""
    tracked = [f for f in frames if not f.outside]
    by_frame = {f.frame: f for f in tracked}
    sizes = [(f.box[2] - f.box[0]) * (f.box[3] - f.box[1]) for f in tracked]
    rep = representative if representative in by_frame else None
    picks = spread_view_frames(np.array([f.frame for f in tracked]), np.array(sizes), rep, n)
    return [(by_frame[frame], role) for frame, role in picks]


def identity_input(video: VideoFrames, track_id: int, frames: Sequence[FrameBox], representative: int | None,
                   registry_nodes: np.ndarray | None, stride: int) -> TrackInput:
    """What Layer 4 needs of one track: frame list, visibility, node per frame, and its views."""
    chosen = view_frames(frames, representative)
    decoded = _decode(video, [fb.frame for fb, _ in chosen])
    views: list[TrackView] = [make_view(decoded[fb.frame], fb.frame, fb.box, _mask(fb, video.source_size), role)
                              for fb, role in chosen]
    index = np.array([f.frame for f in frames], np.int64)
    return TrackInput(track_id=track_id, frames=index, outside=np.array([f.outside for f in frames], bool),
                      views=views,
                      nodes=None if registry_nodes is None else nodes_for_frames(index, registry_nodes, stride),
                      boxes=np.array([f.box for f in frames], np.float64))


def registry_nodes(doc: dict) -> np.ndarray:
    """One Layer 1 node per registry frame: the localization where localized, else entry-map membership."""
    from app.pipeline.identity import combine_assignments
    from app.pipeline.linking import FrameNodes

    fn = FrameNodes.from_topology(doc)
    cut = doc["entry_cut"]["registry_index"]
    entry = [n["id"] for n in doc["nodes"] if n["first_registry"] < cut]
    return combine_assignments(fn.mapping, fn.localized, (max(entry) + 1) if entry else 0)


def quality_with_local3d(quality: dict, cloud_summary: dict) -> dict:
    """The track's quality flags with Layer 3's feasibility filled in (flag `local3d` when infeasible)."""
    out = dict(quality)
    out["local3d"] = {k: cloud_summary[k] for k in ("feasible", "score", "extent", "point_count")}
    out["flags"] = [f for f in quality.get("flags", []) if f != "local3d"] + (
        [] if cloud_summary["feasible"] else ["local3d"])
    return out


def write_cloud_dir(cloud: LocalCloud, out: Path) -> tuple[Path, Path]:
    """Layer 3's files (cloud.ply, cloud.viser, cloud.json) in `out`, replaced as a whole, so a re-run
    never leaves a mix of old and new files."""
    staging = out.with_name(out.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    write_outputs(cloud, staging)
    shutil.rmtree(out, ignore_errors=True)
    staging.rename(out)
    return out / "cloud.ply", out / "cloud.viser"
