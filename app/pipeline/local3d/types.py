"""The fused local cloud of a track (a depth engine's own output, DepthResult, is in app.values).

It is plain numpy + dataclasses so that workers, the CLI, benchmarks and tests share them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class LocalCloud:
    """The local 3D of one track: points in the camera frame of its representative frame.

    Scale is relative (monocular): units are such that the median depth of the lesion region in
    the representative frame is 1.0. Nothing here is millimetres."""

    points: np.ndarray  # (N, 3) float32
    colors: np.ndarray  # (N, 3) uint8
    confidence: np.ndarray  # (N,) float32 in [0, 1]
    depths: list[np.ndarray]  # per reconstructed frame, working resolution, same relative units
    poses: list[np.ndarray | None]  # per reconstructed frame: camera -> representative camera
    frame_indices: list[int]  # video frame index of each reconstructed frame
    rep_frame: int  # video frame index of the representative frame
    extent: float  # robust size of the cloud (relative units)
    score: float  # reconstruction score in [0, 1]
    feasible: bool  # feeds the track's local-3D feasibility flag
    engine: dict[str, str]
    params: dict[str, Any]
    scale: str = "relative"
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def point_count(self) -> int:
        return int(len(self.points))

    def summary(self) -> dict[str, Any]:
        """JSON-ready facts about the cloud (no arrays), for run outputs and the API."""
        return {
            "point_count": self.point_count,
            "extent": round(float(self.extent), 6),
            "score": round(float(self.score), 6),
            "feasible": bool(self.feasible),
            "scale": self.scale,
            "units": "relative: median lesion depth in the representative frame = 1.0",
            "frame": "camera frame of the representative frame (x right, y down, z forward)",
            "rep_frame": int(self.rep_frame),
            "frame_indices": [int(i) for i in self.frame_indices],
            "engine": dict(self.engine),
            "params": self.params,
            "diagnostics": self.diagnostics,
        }

    def write_ply(self, path) -> None:
        from app.pipeline.local3d.ply import write_ply

        write_ply(path, self.points, self.colors, confidence=self.confidence)

    def write_viser(self, path) -> None:
        from app.pipeline.local3d.viser_scene import write_viser

        write_viser(path, self.points, self.colors)
