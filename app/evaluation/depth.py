"""Layer 3 evaluation: the paper's depth protocol.

Per video, 32 linearly spaced frames; each predicted depth map is scaled per frame by the ratio of
medians over the valid ground-truth pixels (monocular depth has no scale); then AbsRel, RMSE (mm)
and delta < 1.25 per frame; a video's figure is the median over its frames; overall = mean of the
per-video medians. Ground truth arrives as arrays: nothing here reads files or runs an engine.

When the frames show the scope's black border, only pixels inside its field of view are scored
(`fov`, found from the RGB frames by app.pipeline.fov.border_mask): the border is not image, and ground
truth that covers it (rendered or registered depth) would otherwise score whatever an engine writes
there. Frames without a border are scored over every valid pixel, as before."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

METRICS = ("absrel", "rmse_mm", "delta125")


@dataclass(frozen=True)
class DepthProtocol:
    frames_per_video: int = 32
    delta: float = 1.25
    min_valid_pixels: int = 16

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def eval_indices(n_frames: int, k: int = 32) -> list[int]:
    """k linearly spaced frame positions in [0, n_frames - 1] (all frames when there are fewer)."""
    if n_frames <= 0:
        return []
    if n_frames <= k:
        return list(range(n_frames))
    return [int(i) for i in np.round(np.linspace(0, n_frames - 1, k)).astype(int)]


def median_scale(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> float:
    ok = valid & (pred > 0) & np.isfinite(pred)
    if not ok.any():
        return float("nan")
    return float(np.median(gt[ok]) / np.median(pred[ok]))


def frame_metrics(pred: np.ndarray, gt_mm: np.ndarray, valid: np.ndarray,
                  protocol: DepthProtocol = DepthProtocol(), fov: np.ndarray | None = None) -> dict[str, float]:
    """Metrics of one frame after per-frame median scaling. pred and gt must have the same shape;
    pixels the prediction leaves empty (<= 0 or NaN) stay in and count as maximally wrong.
    fov (bool, same shape): the scope's field of view; pixels outside it are not scored (None: all)."""
    if pred.shape != gt_mm.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt_mm.shape} differ in size")
    valid = valid & np.isfinite(gt_mm) & (gt_mm > 0)
    if fov is not None:
        if fov.shape != gt_mm.shape:
            raise ValueError(f"FOV mask {fov.shape} and ground truth {gt_mm.shape} differ in size")
        valid = valid & fov
    n = int(valid.sum())
    if n < protocol.min_valid_pixels:
        return {"absrel": float("nan"), "rmse_mm": float("nan"), "delta125": float("nan"),
                "scale": float("nan"), "pixels": n}
    s = median_scale(pred, gt_mm, valid)
    p = np.where(np.isfinite(pred) & (pred > 0), pred, 0.0)[valid].astype(np.float64) * s
    g = gt_mm[valid].astype(np.float64)
    ratio = np.maximum(p / g, g / np.maximum(p, 1e-12))
    return {
        "absrel": float(np.mean(np.abs(p - g) / g)),
        "rmse_mm": float(np.sqrt(np.mean((p - g) ** 2))),
        "delta125": float(np.mean(ratio < protocol.delta)),
        "scale": s,
        "pixels": n,
    }


def fov_summary(fov: np.ndarray | None) -> dict[str, Any]:
    """What the protocol reports about the field-of-view mask of one video."""
    if fov is None:
        return {"applied": False, "masked_fraction": 0.0,
                "reason": "no black border found in the frames: every valid pixel is scored"}
    return {"applied": True, "masked_fraction": round(float(1.0 - fov.mean()), 6),
            "reason": "black scope border found in the frames (app.pipeline.fov.border_mask): pixels outside "
                      "the field of view are not scored and are NaN in the .npy predictions"}


def summarize_video(rows: list[dict[str, float]]) -> dict[str, float]:
    """Median over the video's evaluated frames (frames without valid GT are left out)."""
    out: dict[str, float] = {}
    for m in METRICS:
        vals = np.array([r[m] for r in rows if np.isfinite(r[m])], float)
        out[m] = float(np.median(vals)) if len(vals) else float("nan")
    out["frames"] = int(sum(np.isfinite(r["absrel"]) for r in rows))
    return out


def overall(videos: dict[str, dict[str, float]]) -> dict[str, float]:
    """Mean of the per-video medians."""
    out: dict[str, float] = {}
    for m in METRICS:
        vals = np.array([v[m] for v in videos.values() if np.isfinite(v[m])], float)
        out[m] = float(np.mean(vals)) if len(vals) else float("nan")
    out["videos"] = len(videos)
    return out


def constant_depth(shape: tuple[int, int]) -> np.ndarray:
    """Baseline: one depth everywhere (after median scaling: the frame's median GT depth)."""
    return np.ones(shape, np.float32)


def report(per_method: dict[str, dict[str, list[dict[str, float]]]], protocol: DepthProtocol) -> dict[str, Any]:
    """per_method[method][video] = frame rows -> {method: {videos: {video: summary}, overall}}."""
    out: dict[str, Any] = {"protocol": protocol.as_dict(), "methods": {}}
    for method, videos in per_method.items():
        summaries = {v: summarize_video(rows) for v, rows in videos.items()}
        out["methods"][method] = {"videos": summaries, "overall": overall(summaries), "frames": videos}
    return out


def markdown_table(rep: dict[str, Any]) -> str:
    lines = ["| Method | Video | AbsRel | RMSE (mm) | δ<1.25 | frames |", "|---|---|---|---|---|---|"]
    for method, body in rep["methods"].items():
        for video, s in body["videos"].items():
            lines.append(f"| {method} | {video} | {s['absrel']:.4f} | {s['rmse_mm']:.2f} | {s['delta125']:.4f} | "
                         f"{s['frames']} |")
        o = body["overall"]
        lines.append(f"| {method} | overall (mean of medians) | {o['absrel']:.4f} | {o['rmse_mm']:.2f} | "
                     f"{o['delta125']:.4f} | {o['videos']} videos |")
    return "\n".join(lines) + "\n"
