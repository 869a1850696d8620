"""The default depth engine: needs no weights and runs on a CPU.

Why this design (endoscopy literature): in a colonoscope the only light is at the camera, so image
brightness encodes distance (I ~ albedo cos(phi) / r^2; Okatani & Deguchi 1997, LightDepth 2023) and
gives a dense depth map per frame; but the photometric model's unknowns (camera response, light
spread, albedo) bend its shape. Multi-view geometry between the track's frames (SIFT, essential
matrix, triangulation, bundle adjustment) gives sparse but shape-correct points. The engine fits a
per-track correction of the photometric model to the triangulated points (exponent on depth = gamma
/ albedo mismatch, radial term = light-spread / vignetting mismatch), keeps it only if it predicts
held-out points better, and uses the two-view poses to put every frame in the reference camera
with one consistent scale (cf. densification: dense depth scale-aligned to sparse SLAM points)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from app.engines.base import DepthEngine
from app.engines.depth.multiview import MultiViewParams, PairGeometry, detect, two_view
from app.engines.depth.photometric import PhotometricParams, field_of_view, photometric_depth, ray_grid
from app.pipeline.local3d.intrinsics import scale_intrinsics
from app.values import DepthResult


@dataclass(frozen=True)
class ClassicalDepthParams:
    work_width: int = 320
    photometric: PhotometricParams = field(default_factory=PhotometricParams)
    multiview: MultiViewParams = field(default_factory=MultiViewParams)
    use_multiview: bool = True
    min_correction_points: int = 60
    cv_folds: int = 5
    cv_min_gain: float = 0.03  # correction kept only if held-out median error drops by >= 3 %
    # Camera gamma alone spans 1.0-2.4 (a depth exponent of 0.45-2.2 against the assumed 2.2), so
    # allow a wide range; beyond it a fit is more likely degenerate than a real mismatch.
    max_exponent_change: float = 0.75
    huber_log: float = 0.1  # robust scale of log-depth residuals

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _sample(z: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = z.shape
    u = np.clip(np.round(uv[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(uv[:, 1]).astype(int), 0, h - 1)
    return z[v, u]


def _rho2(K: np.ndarray, uv: np.ndarray) -> np.ndarray:
    x = (uv[:, 0] - K[0, 2]) / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    return x * x + y * y


def _robust_fit(F: np.ndarray, y: np.ndarray, gid: np.ndarray, ngroups: int, scale: float,
                iters: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """y ~ offset[group] + F @ coef by Huber IRLS (a few bad triangulations must not bend it).
    Offsets are profiled out by weighted demeaning within groups (no dummy columns)."""
    wts = np.ones(len(y))
    coef = np.zeros(F.shape[1])
    off = np.zeros(ngroups)
    for _ in range(iters):
        wsum = np.maximum(np.bincount(gid, wts, ngroups), 1e-12)
        ym = np.bincount(gid, wts * y, ngroups) / wsum
        if F.shape[1]:
            Fm = np.stack([np.bincount(gid, wts * F[:, k], ngroups) / wsum for k in range(F.shape[1])], 1)
            Fc, yc = F - Fm[gid], y - ym[gid]
            sw = np.sqrt(wts)
            coef = np.linalg.lstsq(Fc * sw[:, None], yc * sw, rcond=None)[0]
            off = ym - Fm @ coef
        else:
            off = ym
        r = np.abs(y - off[gid] - F @ coef)
        wts = np.where(r <= scale, 1.0, scale / np.maximum(r, 1e-12))
    return coef, off


@dataclass
class Correction:
    exponent: float = 1.0  # z <- z ** exponent * exp(radial * rho^2)
    radial: float = 0.0
    accepted: bool = False
    points: int = 0
    cv_error_plain: float | None = None
    cv_error_corrected: float | None = None

    def apply(self, z: np.ndarray, rho2: np.ndarray) -> np.ndarray:
        if not self.accepted:
            return z
        return (np.power(np.maximum(z, 1e-6), self.exponent) * np.exp(self.radial * rho2)).astype(np.float32)


def fit_correction(samples: list[tuple[np.ndarray, np.ndarray, np.ndarray]], p: ClassicalDepthParams,
                   seed: int = 0) -> Correction:
    """samples: per view of a pair, (log z_photometric, rho^2, log z_triangulated) at the points.
    Each view has its own unknown scale (an offset in log space); shape terms are shared."""
    groups = [(lz, r2, lt) for lz, r2, lt in samples if len(lz) >= 8]
    n = sum(len(g[0]) for g in groups)
    if n < p.min_correction_points or not groups:
        return Correction(points=n)
    lz = np.concatenate([g[0] for g in groups])
    r2 = np.concatenate([g[1] for g in groups])
    y = np.concatenate([g[2] for g in groups]) - lz
    gid = np.concatenate([np.full(len(g[0]), k) for k, g in enumerate(groups)])
    ng = len(groups)
    F = np.stack([lz, r2], 1)
    none = F[:, :0]
    rng = np.random.default_rng(seed)
    fold = rng.integers(0, p.cv_folds, n)
    err_plain, err_full = [], []
    for f in range(p.cv_folds):
        tr, te = fold != f, fold == f
        # A group missing from the training split has no offset: leave its test points out.
        te = te & (np.bincount(gid[tr], minlength=ng) > 0)[gid]
        if te.sum() == 0 or tr.sum() < 10:
            continue
        _, o0 = _robust_fit(none[tr], y[tr], gid[tr], ng, p.huber_log)
        c1, o1 = _robust_fit(F[tr], y[tr], gid[tr], ng, p.huber_log)
        err_plain.append(np.abs(y[te] - o0[gid[te]]))
        err_full.append(np.abs(y[te] - o1[gid[te]] - F[te] @ c1))
    if not err_plain:
        return Correction(points=n)
    e0 = float(np.median(np.concatenate(err_plain)))
    e1 = float(np.median(np.concatenate(err_full)))
    coef, _ = _robust_fit(F, y, gid, ng, p.huber_log)
    b, c = float(coef[0]), float(coef[1])
    accepted = e1 < (1.0 - p.cv_min_gain) * e0 and abs(b) <= p.max_exponent_change
    return Correction(exponent=1.0 + b, radial=c, accepted=accepted, points=n,
                      cv_error_plain=e0, cv_error_corrected=e1)


class ClassicalDepth(DepthEngine):
    name = "classical"
    version = "1.0"

    def __init__(self, params: ClassicalDepthParams | None = None, **_: Any) -> None:
        self.params = params or ClassicalDepthParams()
        self.work_width = self.params.work_width

    def info(self) -> dict[str, str]:
        return {"name": self.name, "version": self.version}

    def estimate(self, frames: list[np.ndarray], masks: list[np.ndarray | None] | None,
                 intrinsics: np.ndarray, ref: int = 0) -> DepthResult:
        if not frames:
            raise ValueError("no frames to reconstruct")
        p = self.params
        H, W = frames[0].shape[:2]
        scale = min(1.0, p.work_width / W)
        w, h = max(8, round(W * scale)), max(8, round(H * scale))
        scale = w / W
        K = scale_intrinsics(np.asarray(intrinsics, float), scale)
        small = [cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) if (w, h) != (W, H) else f
                 for f in frames]
        fovs = [field_of_view(f) for f in small]
        photo = [photometric_depth(f, K, p.photometric, fov) for f, fov in zip(small, fovs, strict=True)]
        z = [d for d, _ in photo]
        conf = [c for _, c in photo]
        n = len(frames)
        poses: list[np.ndarray | None] = [None] * n
        poses[ref] = np.eye(4)
        diag: dict[str, Any] = {"frames": n, "work_size": [w, h]}
        chain: list[tuple[int, int, PairGeometry]] = []
        if p.use_multiview and n > 1:
            feats = []
            for f, c in zip(small, conf, strict=True):
                gray = cv2.cvtColor(f, cv2.COLOR_RGB2GRAY)
                fmask = cv2.erode((c > 0.5).astype(np.uint8), np.ones((7, 7), np.uint8))
                feats.append(detect(gray, fmask, p.multiview))
            # Grow outwards from the reference: a frame that does not register is skipped and the
            # next one is tried against the last registered frame (a longer baseline).
            for order in (range(ref + 1, n), range(ref - 1, -1, -1)):
                last = ref
                for j in order:
                    g = two_view(K, feats[last], feats[j], p.multiview)
                    if g is not None:
                        chain.append((last, j, g))
                        last = j
        corr = Correction()
        rho2 = None
        if chain:
            x, y, _ = ray_grid(K, h, w)
            rho2 = x * x + y * y
            samples = []
            for a, b, g in chain:
                for k, uv, zt in ((a, g.uv_i, g.z_i), (b, g.uv_j, g.z_j)):
                    zp = _sample(z[k], uv)
                    ok = (_sample(conf[k], uv) > 0.5) & (zp > 0) & (zt > 0)
                    samples.append((np.log(zp[ok]), _rho2(K, uv[ok]), np.log(zt[ok])))
            corr = fit_correction(samples, p)
            z = [corr.apply(d, rho2) for d in z]
            # Put every registered frame in the reference camera with the reference's depth units.
            unit = [1.0] * n
            agree = []
            for a, b, g in chain:  # chain order guarantees a is placed before b
                za = _sample(z[a], g.uv_i)
                s = float(np.median(za / g.z_i))
                T_ba = np.eye(4)
                T_ba[:3, :3], T_ba[:3, 3] = g.R, s * g.t
                poses[b] = poses[a] @ np.linalg.inv(T_ba)
                zb = _sample(z[b], g.uv_j)
                unit[b] = float(np.median(s * g.z_j / zb))
                z[b] = (z[b] * unit[b]).astype(np.float32)
                agree.append(float(np.median(np.abs(np.log(za / (s * g.z_i))))))
            diag.update(
                pairs=len(chain),
                inlier_ratio=float(np.median([g.inlier_ratio for _, _, g in chain])),
                parallax_deg=float(np.median([g.parallax_deg for _, _, g in chain])),
                reproj_px=float(np.median([g.reproj_px for _, _, g in chain])),
                points=int(sum(len(g.z_i) for _, _, g in chain)),
                mv_log_residual=float(np.median(agree)),
            )
        diag["registered_fraction"] = float(sum(pp is not None for pp in poses) / n)
        diag["correction"] = asdict(corr)
        return DepthResult(depths=z, confidence=conf, poses=poses, intrinsics=K, work_scale=scale, ref=ref,
                           engine=self.info(), params=p.as_dict(), diagnostics=diag)


class PhotometricOnlyDepth(ClassicalDepth):
    """The photometric half alone (no multi-view): a baseline that shows what multi-view adds."""

    name = "photometric"

    def __init__(self, params: ClassicalDepthParams | None = None, **kw: Any) -> None:
        base = params or ClassicalDepthParams()
        super().__init__(ClassicalDepthParams(**{**asdict_shallow(base), "use_multiview": False}))


def asdict_shallow(p: ClassicalDepthParams) -> dict[str, Any]:
    return {f: getattr(p, f) for f in p.__dataclass_fields__}
