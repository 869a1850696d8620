"""Rule-based track quality flags (the paper's proxy) and the representative-frame choice.

Per-frame measurements are taken inside the track box at the tracker's working resolution; the
track-level flags compare a percentile of them with a recorded constant, and the constants are written
beside every result so a flag can be reproduced."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class QualityParams:
    # Blur: the median Laplacian variance (gray 0-255, working resolution) of the box below this.
    blur_percentile: float = 50.0
    blur_min_sharpness: float = 25.0
    # Washing: specular = V >= specular_value and S <= specular_saturation (HSV, 0-1). A track is washed
    # when the 90th percentile of the per-frame specular share of the box exceeds washing_max_fraction.
    specular_value: float = 0.92
    specular_saturation: float = 0.25
    washing_percentile: float = 90.0
    washing_max_fraction: float = 0.15
    # Drift (mask instability): a step whose mask area changes by more than drift_area_ratio (either
    # way) is a discontinuity; flagged when their share of steps exceeds drift_max_fraction.
    drift_area_ratio: float = 1.5
    drift_max_fraction: float = 0.1
    # Representative frame: weight of centredness and mask stability against sharpness rank.
    representative_min_stability: float = 0.6


@dataclass
class FrameStats:
    frame: int
    sharpness: float
    specular: float
    area: float  # mask pixels (working resolution); box area when there is no mask
    centredness: float  # 1 at the image centre, 0 at a corner


def frame_stats(frame_index: int, rgb: np.ndarray, box: tuple[float, float, float, float],
                mask: np.ndarray | None, params: QualityParams = QualityParams()) -> FrameStats:
    """Measurements of one tracked frame; `box` in the pixels of `rgb`."""
    h, w = rgb.shape[:2]
    x0, y0 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
    x1, y1 = min(w, int(np.ceil(box[2]))), min(h, int(np.ceil(box[3])))
    if x1 - x0 < 3 or y1 - y0 < 3:
        return FrameStats(frame_index, 0.0, 0.0, 0.0, 0.0)
    crop = rgb[y0:y1, x0:x1]
    gray = cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY)
    sharp = float(cv2.Laplacian(gray, cv2.CV_64F).var())
    hsv = cv2.cvtColor(crop, cv2.COLOR_RGB2HSV)
    spec = (hsv[..., 2] >= params.specular_value * 255) & (hsv[..., 1] <= params.specular_saturation * 255)
    area = float(mask.sum()) if mask is not None else float((x1 - x0) * (y1 - y0))
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    dist = np.hypot((cx - w / 2) / (w / 2), (cy - h / 2) / (h / 2)) / np.sqrt(2)
    return FrameStats(frame_index, sharp, float(spec.mean()), area, float(max(0.0, 1.0 - dist)))


def _stability(areas: np.ndarray) -> np.ndarray:
    """Per frame, the worst area ratio (<= 1) to its neighbours: 1 = mask size unchanged."""
    n = len(areas)
    out = np.ones(n)
    a = np.maximum(areas, 1e-6)
    for i in range(n):
        for j in (i - 1, i + 1):
            if 0 <= j < n:
                out[i] = min(out[i], min(a[i], a[j]) / max(a[i], a[j]))
    return out


def representative_frame(stats: list[FrameStats], params: QualityParams = QualityParams()) -> int | None:
    """The sharpest well-centred frame with a stable mask: argmax of sharpness rank x centredness x
    stability, among frames whose stability reaches the minimum (all frames when none does)."""
    if not stats:
        return None
    sharp = np.array([s.sharpness for s in stats])
    rank = (np.argsort(np.argsort(sharp)) + 1) / len(sharp)
    cent = np.array([s.centredness for s in stats])
    stab = _stability(np.array([s.area for s in stats]))
    score = rank * (0.25 + cent) * stab
    ok = stab >= params.representative_min_stability
    if ok.any():
        score = np.where(ok, score, -1.0)
    return stats[int(np.argmax(score))].frame


def quality_flags(stats: list[FrameStats], params: QualityParams = QualityParams()) -> dict:
    """{"flags": [...], "blur": {...}, "washing": {...}, "drift": {...}, "local3d": None, "params": {...}}.

    `local3d` is left for Layer 3 (point-cloud score and extent) to fill."""
    out: dict = {"flags": [], "local3d": None, "params": asdict(params), "frames_measured": len(stats)}
    if not stats:
        out.update(blur=None, washing=None, drift=None)
        return out
    sharp = np.array([s.sharpness for s in stats])
    spec = np.array([s.specular for s in stats])
    areas = np.maximum(np.array([s.area for s in stats]), 1e-6)
    sharp_p = float(np.percentile(sharp, params.blur_percentile))
    spec_p = float(np.percentile(spec, params.washing_percentile))
    if len(areas) > 1:
        ratio = np.maximum(areas[1:] / areas[:-1], areas[:-1] / areas[1:])
        jumps = int((ratio > params.drift_area_ratio).sum())
        jump_share = jumps / len(ratio)
    else:
        jumps, jump_share = 0, 0.0
    out["blur"] = {"sharpness_percentile": sharp_p, "flagged": sharp_p < params.blur_min_sharpness}
    out["washing"] = {"specular_percentile": spec_p, "flagged": spec_p > params.washing_max_fraction}
    out["drift"] = {"area_discontinuities": jumps, "share": jump_share,
                    "flagged": jump_share > params.drift_max_fraction}
    out["flags"] = [k for k in ("blur", "washing", "drift") if out[k]["flagged"]]
    return out
