"""Frame registry: registry index r <-> video frame r*stride <-> timestamp.

The registry is what every layer counts in (gaps, node spans); outputs translate back to video frames."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def choose_stride(frame_count: int, long_procedure_frames: int = 5000) -> int:
    """Stride 2 for full procedures (as REAL-Colon was expanded), 1 for short sequences (as C3VD)."""
    return 2 if frame_count > long_procedure_frames else 1


@dataclass(frozen=True)
class FrameRegistry:
    stride: int
    fps: float
    timestamps: np.ndarray          # (R,) seconds, from the stream's pts
    source_size: tuple[int, int]    # (width, height) of the video
    work_size: tuple[int, int]      # (width, height) frames were decoded at

    @property
    def size(self) -> int:
        return int(self.timestamps.shape[0])

    def video_frame(self, r: int | np.ndarray) -> int | np.ndarray:
        return np.asarray(r) * self.stride if isinstance(r, np.ndarray) else int(r) * self.stride

    @property
    def video_frames(self) -> np.ndarray:
        return np.arange(self.size, dtype=np.int64) * self.stride

    def registry_index(self, video_frame: int) -> int:
        """Nearest registry index to a video frame (clipped to the registry)."""
        r = int(round(video_frame / self.stride))
        return min(max(r, 0), self.size - 1)

    def time_of(self, r: int) -> float:
        return float(self.timestamps[r])

    def work_to_source(self) -> float:
        """Multiply working-resolution pixels by this to get source pixels."""
        return self.source_size[0] / self.work_size[0]

    def to_json(self) -> dict[str, Any]:
        return {
            "stride": self.stride, "fps": self.fps, "size": self.size,
            "source_size": list(self.source_size), "work_size": list(self.work_size),
            "duration_s": float(self.timestamps[-1]) if self.size else 0.0,
        }


class RegistryBuilder:
    """Collects (video frame, time) while the single sequential decode runs."""

    def __init__(self, stride: int, fps: float):
        self.stride, self.fps = stride, fps
        self._times: list[float] = []
        self.source_size: tuple[int, int] = (0, 0)
        self.work_size: tuple[int, int] = (0, 0)

    def add(self, video_frame: int, time_s: float, source_size: tuple[int, int],
            work_shape: tuple[int, ...]) -> int:
        r = len(self._times)
        if video_frame != r * self.stride:
            raise ValueError(f"video frame {video_frame} is not registry index {r} at stride {self.stride}")
        if r == 0:
            self.source_size = source_size
            self.work_size = (int(work_shape[1]), int(work_shape[0]))
        # pts can be missing in damaged streams; fall back to the nominal rate for that frame only.
        self._times.append(time_s if np.isfinite(time_s) else video_frame / max(self.fps, 1e-9))
        return r

    def build(self) -> FrameRegistry:
        times = np.asarray(self._times, dtype=np.float64)
        if times.size:
            times = times - times[0]
        return FrameRegistry(self.stride, self.fps, times, self.source_size, self.work_size)
