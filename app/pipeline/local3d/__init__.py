"""Layer 3, selective local 3D: reconstruct only track intervals, fuse one cloud per track.

Public API (see docs/local3d-format.md):
    subsample_interval(first, last, cap=48, keep=()) -> list[int]
    default_intrinsics(width, height) -> (3, 3) K
    reconstruct_track(frames, masks, intrinsics, engine, rep_index, frame_indices=None, params=FusionParams(),
                      fov="detect") -> LocalCloud   (no depth and no point outside the scope's view)
    restrict_to_fov(result, fov) -> DepthResult       (the rule DepthEngine.reconstruct applies)
    LocalCloud.write_ply(path) / LocalCloud.write_viser(path) / LocalCloud.summary()
    write_outputs(cloud, directory, stem="cloud") -> {"ply", "viser", "json": path}
    write_ply(path, points, colors, confidence=None); write_viser(path, points, colors)
    read_viser(path) -> decoded scene dict; point_clouds(decoded) -> {name: (points, colors)}
"""

from app.pipeline.local3d.fov_depth import restrict_to_fov
from app.pipeline.local3d.intrinsics import default_intrinsics, intrinsics_from, scale_intrinsics
from app.pipeline.local3d.ply import write_ply
from app.pipeline.local3d.reconstruct import (
    FusionParams,
    reconstruct_track,
    reconstruction_score,
    write_outputs,
)
from app.pipeline.local3d.subsample import subsample_interval
from app.pipeline.local3d.types import LocalCloud
from app.pipeline.local3d.viser_scene import point_clouds, read_viser, write_viser
from app.values import DepthResult

__all__ = [
    "DepthResult", "FusionParams", "LocalCloud", "default_intrinsics", "intrinsics_from", "point_clouds",
    "read_viser", "reconstruct_track", "reconstruction_score", "restrict_to_fov", "scale_intrinsics", "subsample_interval",
    "write_outputs", "write_ply", "write_viser",
]
