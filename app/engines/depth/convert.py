"""Turning what learned geometry models output into the project's DepthResult.

Two shapes of output exist: per-frame depth + camera extrinsics (VGGT), and per-frame pointmaps in
one common frame + confidence (DUSt3R / Spann3R / Endo3R). Both are converted here with numpy and
OpenCV only, so the conversion is tested without the models or their weights."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from app.values import DepthResult


def _to_work(K: np.ndarray, src_size: tuple[int, int], work_size: tuple[int, int]) -> tuple[np.ndarray, float]:
    from app.pipeline.local3d.intrinsics import scale_intrinsics

    scale = work_size[0] / src_size[0]
    return scale_intrinsics(np.asarray(K, float), scale), scale


def _conf01(conf: np.ndarray) -> np.ndarray:
    """Models report confidence on their own scale (VGGT / DUSt3R: >= 1, unbounded): map each
    frame's values to [0, 1] by rank so one threshold means the same for every engine."""
    flat = conf.reshape(-1)
    order = np.argsort(np.argsort(flat))
    return (order / max(len(flat) - 1, 1)).reshape(conf.shape).astype(np.float32)


def depth_pose_to_result(depths: np.ndarray, conf: np.ndarray, cam_from_world: np.ndarray, K_src: np.ndarray,
                         src_size: tuple[int, int], ref: int, engine: dict[str, str],
                         params: dict[str, Any]) -> DepthResult:
    """depths (S, h, w) z-depth, conf (S, h, w), cam_from_world (S, 3, 4) or (S, 4, 4) OpenCV
    extrinsics in the model's world frame. Poses become camera-i -> reference camera."""
    S, h, w = depths.shape
    K, scale = _to_work(K_src, src_size, (w, h))
    E = np.zeros((S, 4, 4))
    E[:, :3, :4] = np.asarray(cam_from_world, float)[:, :3, :4]
    E[:, 3, 3] = 1.0
    poses = [E[ref] @ np.linalg.inv(E[i]) for i in range(S)]
    return DepthResult(depths=[d.astype(np.float32) for d in depths], confidence=[_conf01(c) for c in conf],
                       poses=poses, intrinsics=K, work_scale=scale, ref=ref, engine=engine, params=params,
                       diagnostics={"frames": S, "registered_fraction": 1.0, "work_size": [w, h]})


def pointmaps_to_result(points: np.ndarray, conf: np.ndarray, K_src: np.ndarray, src_size: tuple[int, int],
                        ref: int, engine: dict[str, str], params: dict[str, Any],
                        min_conf: float = 0.5, sample: int = 2000, seed: int = 0) -> DepthResult:
    """points (S, h, w, 3) pointmaps in one common frame, conf (S, h, w). Each camera's pose is
    recovered by PnP (RANSAC) of its own pointmap against its pixels with the known intrinsics;
    its depth is the z of its points in that camera. Frames PnP cannot place get pose None."""
    S, h, w, _ = points.shape
    K, scale = _to_work(K_src, src_size, (w, h))
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    uv = np.stack([u, v], -1).reshape(-1, 2)
    rng = np.random.default_rng(seed)
    cw: list[np.ndarray | None] = []
    depths, confs, errs = [], [], []
    for i in range(S):
        c01 = _conf01(conf[i])
        X = points[i].reshape(-1, 3).astype(np.float64)
        good = np.nonzero((c01.reshape(-1) >= min_conf) & np.isfinite(X).all(1))[0]
        E = None
        if len(good) >= 12:
            pick = rng.choice(good, min(sample, len(good)), replace=False)
            ok, rvec, tvec, inl = cv2.solvePnPRansac(X[pick], uv[pick], K, None, reprojectionError=2.0,
                                                     iterationsCount=200, flags=cv2.SOLVEPNP_EPNP)
            if ok and inl is not None and len(inl) >= 12:
                rvec, tvec = cv2.solvePnPRefineLM(X[pick][inl.ravel()], uv[pick][inl.ravel()], K, None, rvec, tvec)
                E = np.eye(4)
                E[:3, :3], E[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
                errs.append(len(inl) / len(pick))
        cw.append(E)
        if E is None:
            depths.append(np.zeros((h, w), np.float32))
            confs.append(np.zeros((h, w), np.float32))
            continue
        Xc = X @ E[:3, :3].T + E[:3, 3]
        z = Xc[:, 2].reshape(h, w)
        depths.append(np.where(z > 0, z, 0).astype(np.float32))
        confs.append(np.where(z > 0, c01, 0).astype(np.float32))
    if cw[ref] is None:
        raise ValueError("the reference frame could not be placed from its pointmap")
    poses = [None if E is None else cw[ref] @ np.linalg.inv(E) for E in cw]
    diag = {"frames": S, "registered_fraction": float(sum(E is not None for E in cw) / S),
            "pnp_inlier_ratio": float(np.median(errs)) if errs else 0.0, "work_size": [w, h]}
    return DepthResult(depths=depths, confidence=confs, poses=poses, intrinsics=K, work_scale=scale, ref=ref,
                       engine=engine, params=params, diagnostics=diag)
