"""The contracts every engine of a role fulfils. Small on purpose: name, version, availability, one call.

Frames are RGB uint8 arrays (H, W, 3) throughout the project; masks are bool arrays (H, W)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np


class Engine(ABC):  # noqa: B024 - the shared part of every role's ABC
    name: str = "engine"
    version: str = "0"

    @classmethod
    def is_available(cls) -> tuple[bool, str]:
        """(available, reason). Deep engines say plainly what is missing (checkpoint, package, device)."""
        return True, "ok"

    def info(self) -> dict[str, Any]:
        return {"name": self.name, "version": self.version}


class Descriptor(Engine):
    @abstractmethod
    def describe(self, frames: list[np.ndarray], mask: np.ndarray | None = None) -> np.ndarray:
        """(N, D) float32, rows L2-normalised."""


class Tracker(Engine):
    @abstractmethod
    def propagate(self, frames: list[np.ndarray], prompt_box: tuple[float, float, float, float],
                  direction: str) -> list[Any]:
        """Masklet frames starting at frames[0] (the prompt frame) going `direction`."""


class DepthEngine(Engine):
    @abstractmethod
    def reconstruct(self, frames: list[np.ndarray], masks: list[np.ndarray | None],
                    intrinsics: np.ndarray) -> Any:
        """Depths, poses and a point cloud for one track interval."""


class Embedder(Engine):
    @abstractmethod
    def embed(self, crops: list[np.ndarray]) -> np.ndarray:
        """(N, D) float32 appearance embeddings."""
