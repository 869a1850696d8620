"""Recalibration of ColonMapper's thresholds for this run's descriptor and verifier.

ColonMapper's numbers (tau_s 0.6 for NetVLAD, > 100 LoFTR matches, tau_L 0.5 on raw cosine) belong to
its learned descriptor. A classical descriptor lives on another similarity scale, so each run measures
its own scale on frames of the same procedure, without any ground truth:
- tau_s: a low percentile of the similarity of frames `tau_s_lag` apart (default min_update_gap + 1 =
  4). The state machine closes a node on a non-redundant frame that comes within 3 frames of the last
  view, so frames that close must nearly always be 'redundant'; the percentile sets how often the
  camera's motion (or water, or a wall) may break that. (The '90-95th percentile' of the reference
  notes reads as: 90-95 % of such pairs are redundant.)
- min_inliers: a low percentile of inlier counts between frames `inlier_lag` apart (the distance of the
  first forced check), floored well above what RANSAC fits to random matches.
- sim_lo / sim_hi: the median similarity of frames far apart in time (mostly other places) and of
  consecutive frames; localization rescales top-K similarities into [0.2, 1] between them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CalibrationParams:
    enabled: bool = True
    tau_s_lag: int = 4
    tau_s_percentile: float = 10.0
    tau_s_bounds: tuple[float, float] = (0.3, 0.995)
    inlier_lag: int = 7
    inlier_percentile: float = 20.0
    # just above the median inlier count of frame pairs > 300 apart (13 on a 1500-frame app.synth
    # procedure): at 20 a third of the 7-apart checks failed and 62 of 93 proto-nodes became rejects
    inlier_floor: int = 14
    inlier_ceiling: int = 80
    inlier_pairs: int = 300
    far_lag: int = 300              # registry frames: 'far apart in time'
    far_pairs: int = 5000
    far_percentile: float = 50.0    # sim_lo: this percentile of far-apart similarities
    seed: int = 0


@dataclass(frozen=True)
class Calibration:
    tau_s: float
    min_inliers: int
    sim_lo: float
    sim_hi: float
    consecutive_sim_median: float
    inlier_median: float
    source: str                     # "recalibrated" or "defaults"

    def to_json(self) -> dict[str, Any]:
        # exact values: they are the thresholds the run used, repeated in params
        return {k: (None if isinstance(v, float) and v != v else v) for k, v in asdict(self).items()}


def calibrate(descriptors: np.ndarray, inliers: Callable[[int, int], int], params: CalibrationParams,
              default_tau_s: float, default_min_inliers: int) -> Calibration:
    size = descriptors.shape[0]
    rng = np.random.default_rng(params.seed)
    if not params.enabled or size < 16:
        return Calibration(default_tau_s, default_min_inliers, 0.0, 1.0, float("nan"), float("nan"), "defaults")
    consecutive = np.einsum("ij,ij->i", descriptors[:-1], descriptors[1:])
    lag_s = max(1, min(params.tau_s_lag, size - 1))
    lagged = np.einsum("ij,ij->i", descriptors[:-lag_s], descriptors[lag_s:])
    lo_b, hi_b = params.tau_s_bounds
    tau_s = float(np.clip(np.percentile(lagged, params.tau_s_percentile), lo_b, hi_b))
    sim_hi = float(np.median(consecutive))

    far = min(params.far_lag, max(size // 3, 1))
    n = params.far_pairs
    a = rng.integers(0, size, n)
    b = rng.integers(0, size, n)
    keep = np.abs(a - b) > far
    if keep.sum() >= 20:
        sim_lo = float(np.percentile(np.einsum("ij,ij->i", descriptors[a[keep]], descriptors[b[keep]]),
                                     params.far_percentile))
    else:
        sim_lo = float(np.percentile(consecutive, 1)) - 0.1
    sim_lo = min(sim_lo, sim_hi - 1e-3)

    lag = min(params.inlier_lag, size - 1)
    starts = rng.choice(size - lag, size=min(params.inlier_pairs, size - lag), replace=False)
    counts = np.array([inliers(int(s + lag), int(s)) for s in starts])
    min_inl = int(np.clip(np.percentile(counts, params.inlier_percentile), params.inlier_floor,
                          params.inlier_ceiling))
    return Calibration(tau_s, min_inl, sim_lo, sim_hi, float(np.median(consecutive)),
                       float(np.median(counts)), "recalibrated")


def calibration_params_json(p: CalibrationParams) -> dict[str, Any]:
    d = asdict(p)
    d["tau_s_bounds"] = list(p.tau_s_bounds)
    return d
