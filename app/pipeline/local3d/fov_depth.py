"""The field-of-view rule of Layer 3: outside the scope's view there is no depth.

Real endoscope images have a black border (the octagonal or circular edge of the optics' image).
Whatever an engine writes there is not a measurement of anything, so every engine's result goes
through `restrict_to_fov` (applied once, in `DepthEngine.reconstruct`): depth becomes NaN and
confidence 0 outside the mask, which keeps those pixels out of point clouds (fusion needs confident,
positive depth) and out of the `.npy` predictions of the depth protocol. Inside the view, 0 keeps its
meaning of "no estimate here" (e.g. a frame PnP could not place)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from app.values import DepthResult

INVALID = float("nan")  # depth outside the field of view


def fov_at(fov: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A bool FOV mask at another (h, w): a pixel is in the view when most of its area is."""
    fov = np.asarray(fov, bool)
    if fov.shape == tuple(shape):
        return fov
    h, w = shape
    return cv2.resize(fov.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) >= 0.5


def restrict_to_fov(result: DepthResult, fov: np.ndarray | None) -> DepthResult:
    """`result` with depth NaN and confidence 0 outside `fov` (bool, any resolution of the same
    frames; resized to the engine's working resolution). fov None (no border): unchanged depths.
    Records `diagnostics["fov"]` = {border, masked_fraction (of working pixels), outside}."""
    if fov is None:
        return replace(result, diagnostics={**result.diagnostics,
                                            "fov": {"border": False, "masked_fraction": 0.0}})
    depths, confidence, masked = [], [], []
    for d, c in zip(result.depths, result.confidence, strict=True):
        inside = fov_at(fov, d.shape)
        depths.append(np.where(inside, d, np.float32(INVALID)).astype(np.float32))
        confidence.append(np.where(inside, c, 0).astype(np.float32))
        masked.append(float(1.0 - inside.mean()))
    diag = {**result.diagnostics, "fov": {"border": True, "masked_fraction": round(float(np.mean(masked)), 6),
                                          "outside": "depth NaN, confidence 0"}}
    return replace(result, depths=depths, confidence=confidence, diagnostics=diag)
