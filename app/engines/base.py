"""The contracts every engine of a role fulfils. Small on purpose: name, version, availability, one call.

A role's abstract class is what every engine of the role implements (ROLES); what only some engines
offer is an optional capability, a `typing.Protocol` that callers test with `isinstance` (a streaming
descriptor, a streaming tracker, an embedder that verifies matches). tests/engines/test_contracts.py
checks each catalog entry's signatures against both.

Frames are RGB uint8 arrays (H, W, 3) throughout the project; masks are bool arrays (H, W)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from typing import Any, Protocol, runtime_checkable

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
    """Engines implement `estimate`; callers call `reconstruct`, the one place where the field-of-view
    rule holds for every engine: outside the scope's view (its black border) depth is NaN and
    confidence 0 (app/pipeline/local3d/fov_depth.py), so no engine can put depth or points there."""

    # Frames are downscaled to this width to find the border (the mask is scaled back): the view's
    # outline does not need full resolution, and 48 frames at 1240 px would cost seconds.
    fov_detect_width = 640
    # The widest frames the engine uses: Layer 3 decodes a track's frames at this width (with the
    # intrinsics scaled to match) instead of at source size only for the engine to shrink them.
    # None: frames at source size.
    work_width: int | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "reconstruct" in cls.__dict__:
            raise TypeError(f"{cls.__name__} overrides DepthEngine.reconstruct, which applies the field-of-view "
                            "rule for every engine: implement estimate() instead")

    @abstractmethod
    def estimate(self, frames: list[np.ndarray], masks: list[np.ndarray | None] | None,
                 intrinsics: np.ndarray, ref: int = 0) -> Any:
        """The engine's own DepthResult for one track interval (depths, confidence, poses)."""

    def reconstruct(self, frames: list[np.ndarray], masks: list[np.ndarray | None] | None,
                    intrinsics: np.ndarray, ref: int = 0, fov: np.ndarray | str | None = "detect") -> Any:
        """Depths, poses and confidence for one track interval, NaN / 0 outside the field of view.

        fov: "detect" (default) finds the border in these frames (app.pipeline.fov.border_mask);
        a bool mask (any resolution of these frames) is used as given; None means the frames have
        no border. The result's diagnostics["fov"] says whether a mask was applied and what share
        of the working pixels it took out."""
        from app.pipeline.fov import border_mask
        from app.pipeline.local3d.fov_depth import restrict_to_fov

        result = self.estimate(frames, masks, intrinsics, ref=ref)
        if isinstance(fov, str):
            if fov != "detect":
                raise ValueError(f"fov must be 'detect', a bool mask or None, got {fov!r}")
            fov = border_mask(frames, max_width=self.fov_detect_width)
        return restrict_to_fov(result, fov)


class Embedder(Engine):
    @abstractmethod
    def embed(self, crops: list[np.ndarray], masks: list[np.ndarray | None] | None = None) -> np.ndarray:
        """(N, D) float32 appearance embeddings of RGB crops; masks[i] (bool, the crop's size) marks the
        lesion inside crops[i], None: the whole crop."""


ROLES: dict[str, type[Engine]] = {"descriptor": Descriptor, "tracker": Tracker, "depth": DepthEngine,
                                  "embedder": Embedder}


# --- optional capabilities ---------------------------------------------------------------------------
# runtime_checkable: isinstance() checks that the methods exist, not their signatures; the contract test
# checks those.

@runtime_checkable
class Described(Protocol):
    """Anything that says what it is (every Engine does; a caller's stand-in may not)."""

    def info(self) -> dict[str, Any]: ...


@runtime_checkable
class StreamingDescriptor(Protocol):
    """A descriptor that takes frames one at a time during the decode (local features kept, frames not),
    then learns its vocabulary from them (`fit`, unless it carries a `model` already) and encodes them."""

    def extract(self, frame: np.ndarray, mask: np.ndarray | None = None) -> Any: ...

    def fit(self, features: list[Any]) -> None: ...

    def encode(self, features: list[Any], batch: int = 512) -> np.ndarray: ...


@runtime_checkable
class StreamingPropagation(Protocol):
    """A tracker that consumes frames lazily and yields one masklet frame per frame consumed, so the
    caller stops decoding once the target is lost (app/engines/tracker/common.py)."""

    def propagate_iter(self, frames: Iterable[np.ndarray], prompt_box: tuple[float, float, float, float],
                       direction: str) -> Iterator[Any]: ...


@runtime_checkable
class MatchVerifier(Protocol):
    """An embedder that also verifies two views by matching local features (RANSAC inliers)."""

    def features(self, crop: np.ndarray, mask: np.ndarray | None) -> Any: ...

    def inliers(self, fa: Any, fb: Any) -> int: ...


def describe_engine(engine: object) -> dict[str, Any]:
    """The engine's info(), or its class name for an object without one."""
    return engine.info() if isinstance(engine, Described) else {"name": type(engine).__name__}


def verifier_of(embedder: object) -> MatchVerifier | None:
    """The embedder itself when it can verify matches, else None (identity then scores without it)."""
    return embedder if isinstance(embedder, MatchVerifier) else None
