"""What a depth engine hands back for one interval, and the fused local cloud of a track.

Both are plain numpy + dataclasses so that workers, the CLI, benchmarks and tests share them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class DepthResult:
    """One engine run over the frames of an interval (in the order given).

    depths[i]      (h, w) float32 z-depth along the optical axis of frame i, at the engine's working
                   resolution (h, w); relative units, 0 where the engine has no estimate, NaN
                   outside the scope's field of view (`DepthEngine.reconstruct` applies that rule
                   for every engine, see fov_depth.py).
    confidence[i]  (h, w) float32 in [0, 1], 0 where depth is invalid (and outside the view).
    poses[i]       (4, 4) float64 camera-i -> reference-camera transform (reference = frames[ref]);
                   None where the engine could not place the frame.
    intrinsics     (3, 3) K at the working resolution (the source K scaled by `work_scale`).
    work_scale     working width / source width.
    """

    depths: list[np.ndarray]
    confidence: list[np.ndarray]
    poses: list[np.ndarray | None]
    intrinsics: np.ndarray
    work_scale: float
    ref: int = 0
    engine: dict[str, str] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def depth_at(self, i: int, size: tuple[int, int]) -> np.ndarray:
        """Frame i's depth resized to (width, height), e.g. back to the source frame size.

        NaN (outside the field of view) does not bleed into the view: each output pixel interpolates
        its finite neighbours only, and is NaN where it has none."""
        import cv2

        d = self.depths[i]
        bad = ~np.isfinite(d)
        if not bad.any():
            return cv2.resize(d, size, interpolation=cv2.INTER_LINEAR).astype(np.float32)
        num = cv2.resize(np.where(bad, 0, d).astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
        den = cv2.resize((~bad).astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 1e-3, num / den, np.nan).astype(np.float32)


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
        from app.pipeline.geometry.ply import write_ply

        write_ply(path, self.points, self.colors, confidence=self.confidence)

    def write_viser(self, path) -> None:
        from app.pipeline.geometry.viser_scene import write_viser

        write_viser(path, self.points, self.colors)
