"""Layer 2 tracks -> Layer 4 inputs: frames, outside flags, boxes, first/representative/last views with
their masks (tracker masks are at the tracker's working size; the crop is cut at source size), and the
Layer 1 node of every frame."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from app.pipeline.identity.candidates import combine_assignments
from app.pipeline.identity.types import TrackInput
from app.pipeline.identity.views import make_view
from app.pipeline.masks import rle_decode

VIEW_ROLES = ("representative", "first", "last")


def view_frames(track: Any) -> dict[str, int]:
    """role -> video frame, for the roles the track has (duplicates dropped, representative kept)."""
    out: dict[str, int] = {}
    for role in VIEW_ROLES:
        f = getattr(track, role, None)
        if f is not None and int(f) not in out.values():
            out[role] = int(f)
    return out


def track_input(track_id: int, track: Any, frames_rgb: dict[int, np.ndarray], frame_nodes: Any = None,
                entry_nodes: int | None = None) -> TrackInput:
    """`track`: app.pipeline.tracking.Track; `frames_rgb`: source-size RGB of at least view_frames(track);
    `frame_nodes`: app.pipeline.linking.FrameNodes or None; `entry_nodes`: the entry map's node count."""
    by_frame = {int(tf.frame): tf for tf in track.frames}
    frames = np.array(sorted(by_frame), dtype=np.int64)
    outside = np.array([bool(by_frame[f].outside) for f in frames])
    boxes = np.array([by_frame[f].box for f in frames], dtype=np.float64).reshape(-1, 4)
    views = []
    for role, f in view_frames(track).items():
        tf = by_frame.get(f)
        if tf is None or f not in frames_rgb:
            continue
        rgb = frames_rgb[f]
        mask = None
        if tf.mask_rle is not None:
            small = rle_decode(tf.mask_rle).astype(np.uint8)
            mask = cv2.resize(small, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST).astype(bool)
        views.append(make_view(rgb, f, tf.box, mask, role))
    if not views:
        raise ValueError(f"track {track_id}: none of its view frames {view_frames(track)} was supplied")
    nodes = None
    if frame_nodes is not None:
        mapping, localized = frame_nodes.at(frames)
        nodes = combine_assignments(mapping, localized, entry_nodes)
    return TrackInput(track_id=track_id, frames=frames, outside=outside, views=views, nodes=nodes, boxes=boxes)
