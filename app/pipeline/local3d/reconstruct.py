"""Layer 3 driver: one track interval -> one coloured point cloud around the lesion.

The engine (any DepthEngine) turns the frames into depths and poses; this module keeps the points
around the lesion, brings them into the representative frame's camera, merges them on a voxel grid
with confidence, normalises the relative scale and scores how far the result can be trusted."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from app.pipeline.local3d.types import LocalCloud
from app.values import DepthResult


@dataclass(frozen=True)
class FusionParams:
    margin: float = 0.5  # region = lesion mask dilated by this fraction of its box size
    no_mask_region: float = 0.6  # without a mask: the central part of the view (fraction of each side)
    pixel_step: int = 2  # sample every n-th working pixel of a region
    min_confidence: float = 0.3
    voxels_across: int = 160  # voxel size = extent / this (merges repeated views of a surface)
    max_points: int = 200_000
    frame_decay: float = 0.1  # confidence *= exp(-decay * |frames from representative|)
    # Score = weighted mean of these evidence terms, each in [0, 1]; feasible above the threshold.
    w_registered: float = 0.35
    w_agreement: float = 0.35
    w_coverage: float = 0.30
    agreement_scale: float = 0.25  # log-depth residual at which multi-view agreement counts 0
    feasible_score: float = 0.5
    feasible_min_points: int = 500

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def lesion_region(mask: np.ndarray | None, shape: tuple[int, int], p: FusionParams) -> np.ndarray:
    h, w = shape
    if mask is None or not mask.any():
        region = np.zeros((h, w), bool)
        mh, mw = int(h * (1 - p.no_mask_region) / 2), int(w * (1 - p.no_mask_region) / 2)
        region[mh:h - mh, mw:w - mw] = True
        return region
    m = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    ys, xs = np.nonzero(m)
    if len(xs) == 0:
        return lesion_region(None, shape, p)
    size = max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
    k = max(1, int(round(p.margin * size))) * 2 + 1
    return cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)


def _voxel_merge(P: np.ndarray, C: np.ndarray, W: np.ndarray, voxel: float):
    key = np.floor(P / voxel).astype(np.int64)
    key -= key.min(axis=0)
    span = key.max(axis=0) + 1
    # One int64 per voxel: a 1-D unique is far cheaper than unique over rows.
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    _, inv = np.unique(flat, return_inverse=True)
    inv = inv.ravel()
    n = inv.max() + 1
    wsum = np.bincount(inv, W, n)
    Pm = np.stack([np.bincount(inv, W * P[:, k], n) for k in range(3)], 1) / wsum[:, None]
    Cm = np.stack([np.bincount(inv, W * C[:, k], n) for k in range(3)], 1) / wsum[:, None]
    Wm = np.bincount(inv, W * W, n) / wsum  # confidence-weighted mean confidence
    count = np.bincount(inv, minlength=n)
    # More views agreeing on a voxel make it more certain, saturating at 4 views.
    Wm = Wm * np.minimum(1.0, 0.5 + count / 8.0)
    return Pm, Cm, Wm


def robust_extent(points: np.ndarray) -> float:
    """Diagonal of the 2nd-98th percentile box: one flyaway point does not set the size."""
    if len(points) < 2:
        return 0.0
    lo, hi = np.percentile(points, [2, 98], axis=0)
    return float(np.linalg.norm(hi - lo))


def fuse(result: DepthResult, frames: list[np.ndarray], masks: list[np.ndarray | None] | None,
         p: FusionParams = FusionParams()) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """points, colors, confidence in the reference camera, and the normalisation facts."""
    K = result.intrinsics
    ref = result.ref
    h, w = result.depths[ref].shape
    masks = masks if masks is not None else [None] * len(frames)
    u, v = np.meshgrid(np.arange(0, w, p.pixel_step), np.arange(0, h, p.pixel_step))
    u, v = u.ravel(), v.ravel()
    xs, ys = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    ref_region = lesion_region(masks[ref], (h, w), p)
    ref_valid = ref_region & (result.confidence[ref] > p.min_confidence) & (result.depths[ref] > 0)
    zr = result.depths[ref][ref_valid]
    unit = float(np.median(zr)) if len(zr) else float(np.median(result.depths[ref][result.depths[ref] > 0]))
    Ps, Cs, Ws = [], [], []
    for i, (frame, pose) in enumerate(zip(frames, result.poses, strict=True)):
        if pose is None:
            continue
        region = lesion_region(masks[i], (h, w), p)[v, u]
        z = result.depths[i][v, u]
        c = result.confidence[i][v, u]
        keep = region & (c > p.min_confidence) & (z > 0)
        if not keep.any():
            continue
        X = np.stack([xs[keep] * z[keep], ys[keep] * z[keep], z[keep]], 1) / unit
        X = X @ pose[:3, :3].T + pose[:3, 3] / unit
        small = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA) if frame.shape[:2] != (h, w) else frame
        Ps.append(X)
        Cs.append(small[v[keep], u[keep]].astype(np.float64))
        Ws.append(c[keep] * np.exp(-p.frame_decay * abs(i - ref)))
    if not Ps:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), np.zeros(0, np.float32), {"unit": unit}
    P, C, W = np.concatenate(Ps), np.concatenate(Cs), np.concatenate(Ws)
    ext = robust_extent(P)
    if ext > 0:
        P, C, W = _voxel_merge(P, C, W, ext / p.voxels_across)
    if len(P) > p.max_points:
        top = np.argsort(-W)[: p.max_points]
        P, C, W = P[top], C[top], W[top]
    facts = {"unit": unit, "ref_region_coverage": float(ref_valid.sum() / max(ref_region.sum(), 1))}
    return (P.astype(np.float32), np.clip(np.round(C), 0, 255).astype(np.uint8),
            np.clip(W, 0, 1).astype(np.float32), facts)


def reconstruction_score(diag: dict[str, Any], coverage: float, p: FusionParams) -> tuple[float, dict[str, float]]:
    """[0, 1]: registered share of frames, multi-view agreement of depth with triangulation, and
    how much of the lesion region in the representative frame has confident depth. Engines that do
    not report multi-view evidence get 0 for it: single-view depth alone is not a reconstruction."""
    registered = float(diag.get("registered_fraction", 0.0)) if diag.get("frames", 0) > 1 else 0.0
    resid = diag.get("mv_log_residual")
    agreement = 0.0 if resid is None else float(np.clip(1.0 - resid / p.agreement_scale, 0.0, 1.0))
    terms = {"registered": registered, "agreement": agreement, "coverage": float(np.clip(coverage, 0, 1))}
    total = p.w_registered + p.w_agreement + p.w_coverage
    score = (p.w_registered * registered + p.w_agreement * agreement + p.w_coverage * terms["coverage"]) / total
    return float(score), terms


def reconstruct_track(frames: list[np.ndarray], masks: list[np.ndarray | None] | None, intrinsics: np.ndarray | None,
                      engine: Any, rep_index: int, frame_indices: list[int] | None = None,
                      params: FusionParams = FusionParams(), fov: np.ndarray | str | None = "detect") -> LocalCloud:
    """Local 3D of one track interval.

    frames: the (already subsampled, see subsample_interval) RGB frames of the interval, in order;
    masks: the track's bool mask per frame (None where none); intrinsics: K of the source frames
    (None: default_intrinsics, recorded as such); rep_index: position of the representative frame in `frames`;
    frame_indices: video frame index of each frame (for the outputs); fov: the scope's field of view
    ("detect": found in these frames; a bool mask; None: no border), passed to the engine, which gives
    no depth outside it, so the cloud has no point from the black border."""
    if not frames:
        raise ValueError("a track interval needs at least one frame")
    if not 0 <= rep_index < len(frames):
        raise ValueError(f"rep_index {rep_index} outside the {len(frames)} frames")
    if masks is not None and len(masks) != len(frames):
        raise ValueError(f"{len(frames)} frames but {len(masks)} masks")
    frame_indices = list(range(len(frames))) if frame_indices is None else [int(i) for i in frame_indices]
    source = "given"
    if intrinsics is None:
        from app.pipeline.local3d.intrinsics import default_intrinsics

        intrinsics, source = default_intrinsics(frames[0].shape[1], frames[0].shape[0]), "default_intrinsics"
    result: DepthResult = engine.reconstruct(frames, masks, intrinsics, ref=rep_index, fov=fov)
    points, colors, conf, facts = fuse(result, frames, masks, params)
    score, terms = reconstruction_score(result.diagnostics, facts.get("ref_region_coverage", 0.0), params)
    unit = facts["unit"]
    depths = [(d / unit).astype(np.float32) for d in result.depths]
    poses = [None if T is None else _rescaled(T, unit) for T in result.poses]
    extent = robust_extent(points)
    feasible = bool(score >= params.feasible_score and len(points) >= params.feasible_min_points and extent > 0)
    return LocalCloud(points=points, colors=colors, confidence=conf, depths=depths, poses=poses,
                      frame_indices=frame_indices, rep_frame=frame_indices[rep_index], extent=extent,
                      score=score, feasible=feasible, engine=dict(result.engine),
                      params={"fusion": params.as_dict(), "engine": result.params},
                      diagnostics={**_jsonable(result.diagnostics), "score_terms": terms,
                                   "work_scale": result.work_scale, "intrinsics_source": source,
                                   "intrinsics": np.asarray(intrinsics).tolist(),
                                   "intrinsics_work": np.asarray(result.intrinsics).tolist()})


def _rescaled(T: np.ndarray, unit: float) -> np.ndarray:
    T = np.array(T, dtype=np.float64, copy=True)
    T[:3, 3] /= unit
    return T


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, val in d.items():
        if isinstance(val, np.generic):
            val = val.item()
        elif isinstance(val, np.ndarray):
            val = val.tolist()
        out[k] = val
    return out


def write_outputs(cloud: LocalCloud, directory, stem: str = "cloud") -> dict[str, str]:
    """The per-track files: <stem>.ply, <stem>.viser and <stem>.json (the summary). Returns the paths."""
    import json
    from pathlib import Path

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    paths = {"ply": d / f"{stem}.ply", "viser": d / f"{stem}.viser", "json": d / f"{stem}.json"}
    cloud.write_ply(paths["ply"])
    cloud.write_viser(paths["viser"])
    paths["json"].write_text(json.dumps(cloud.summary(), indent=1))
    return {k: str(v) for k, v in paths.items()}
