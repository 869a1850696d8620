"""Two-view structure between frames of one track: SIFT matches, essential matrix (RANSAC),
triangulation and a small bundle adjustment (scipy least_squares, Huber loss) of the relative pose
and the points. The baseline has unit length: metric scale is unobservable in monocular video."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix


@dataclass(frozen=True)
class MultiViewParams:
    max_features: int = 1500
    # Mucosa is low-contrast: SIFT's default contrast threshold (0.04) finds almost nothing on it.
    contrast_threshold: float = 0.01
    ratio: float = 0.8  # Lowe's ratio test
    ransac_px: float = 1.0
    min_inliers: int = 25
    min_parallax_deg: float = 0.5  # median triangulation angle; below it depth is noise
    max_reproj_px: float = 2.0
    ba_iterations: int = 20
    ba_max_points: int = 100  # the pose is refined on a subset; the rest are re-triangulated

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Features:
    kp: np.ndarray  # (N, 2) pixel coordinates
    desc: np.ndarray | None


@dataclass
class PairGeometry:
    """x_j = R @ x_i + t (camera i -> camera j), |t| = 1; points triangulated with that baseline."""

    R: np.ndarray
    t: np.ndarray
    uv_i: np.ndarray  # (M, 2) pixels in frame i
    uv_j: np.ndarray
    z_i: np.ndarray  # (M,) depth of each point in camera i (unit baseline)
    z_j: np.ndarray
    inlier_ratio: float
    parallax_deg: float
    reproj_px: float


def detect(gray: np.ndarray, mask: np.ndarray | None, params: MultiViewParams) -> Features:
    # CLAHE lifts the faint mucosal texture that SIFT needs in the dim parts of the view.
    g = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8)).apply(gray)
    sift = cv2.SIFT_create(nfeatures=params.max_features, contrastThreshold=params.contrast_threshold)
    kps, desc = sift.detectAndCompute(g, None if mask is None else mask.astype(np.uint8) * 255)
    if not kps:
        return Features(np.zeros((0, 2), np.float32), None)
    return Features(np.array([k.pt for k in kps], np.float32), desc)


def _match(a: Features, b: Features, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    if a.desc is None or b.desc is None or len(a.kp) < 8 or len(b.kp) < 8:
        return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(a.desc, b.desc, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    ia = np.array([m.queryIdx for m in good], int)
    ib = np.array([m.trainIdx for m in good], int)
    return a.kp[ia], b.kp[ib]


def _project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:3]


def _triangulate(K: np.ndarray, R: np.ndarray, t: np.ndarray, ui: np.ndarray, uj: np.ndarray) -> np.ndarray:
    P1 = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = K @ np.hstack([R, t.reshape(3, 1)])
    Xh = cv2.triangulatePoints(P1, P2, ui.T.astype(np.float64), uj.T.astype(np.float64))
    return (Xh[:3] / Xh[3]).T


def _bundle_adjust(K, R, t, X, ui, uj, iterations):
    """Refine (R, t, X) on reprojection error in both views; t renormalised to unit length after."""
    n = len(X)
    rvec0 = cv2.Rodrigues(R)[0].ravel()
    x0 = np.concatenate([rvec0, t.ravel(), X.ravel()])

    def residuals(p):
        Rj = cv2.Rodrigues(p[:3])[0]
        Xs = p[6:].reshape(n, 3)
        ri = _project(K, Xs) - ui
        rj = _project(K, Xs @ Rj.T + p[3:6]) - uj
        # Gauge: keep the baseline at unit length (a soft constraint is enough for least_squares).
        return np.concatenate([ri.ravel(), rj.ravel(), [10.0 * (np.linalg.norm(p[3:6]) - 1.0)]])

    S = lil_matrix((4 * n + 1, 6 + 3 * n), dtype=int)
    idx = np.arange(n)
    for k in range(3):
        S[2 * idx, 6 + 3 * idx + k] = 1
        S[2 * idx + 1, 6 + 3 * idx + k] = 1
        S[2 * n + 2 * idx, 6 + 3 * idx + k] = 1
        S[2 * n + 2 * idx + 1, 6 + 3 * idx + k] = 1
    S[2 * n:4 * n, :6] = 1
    S[4 * n, 3:6] = 1
    sol = least_squares(residuals, x0, jac_sparsity=S, loss="huber", f_scale=1.0, max_nfev=iterations,
                        x_scale="jac", method="trf")
    p = sol.x
    Rj = cv2.Rodrigues(p[:3])[0]
    tj = p[3:6]
    s = np.linalg.norm(tj)
    return Rj, tj / s, p[6:].reshape(n, 3) / s


def two_view(K: np.ndarray, fa: Features, fb: Features, params: MultiViewParams) -> PairGeometry | None:
    """Relative pose and triangulated matches between two frames, or None when the geometry is
    not trustworthy (too few inliers, too little parallax, points behind a camera)."""
    ui, uj = _match(fa, fb, params.ratio)
    if len(ui) < params.min_inliers:
        return None
    try:
        E, inl = cv2.findEssentialMat(ui, uj, K, method=cv2.RANSAC, prob=0.999, threshold=params.ransac_px)
        if E is None or E.shape != (3, 3):
            return None
        n_inl, R, t, inl2 = cv2.recoverPose(E, ui, uj, K, mask=inl.copy())
    except cv2.error:
        return None  # degenerate configuration (e.g. a static view): no two-view geometry
    keep = inl2.ravel() > 0
    if keep.sum() < params.min_inliers:
        return None
    ui, uj = ui[keep], uj[keep]
    t = t.ravel() / np.linalg.norm(t)
    X = _triangulate(K, R, t, ui, uj)
    Xj = X @ R.T + t
    front = (X[:, 2] > 0) & (Xj[:, 2] > 0)
    if front.sum() < params.min_inliers:
        return None
    ui, uj, X = ui[front], uj[front], X[front]
    if len(X) > params.ba_max_points:
        sub = np.random.default_rng(0).choice(len(X), params.ba_max_points, replace=False)
        R, t, _ = _bundle_adjust(K, R, t, X[sub], ui[sub], uj[sub], params.ba_iterations)
        X = _triangulate(K, R, t, ui, uj)
    else:
        R, t, X = _bundle_adjust(K, R, t, X, ui, uj, params.ba_iterations)
    Xj = X @ R.T + t
    err = np.maximum(np.linalg.norm(_project(K, X) - ui, axis=1), np.linalg.norm(_project(K, Xj) - uj, axis=1))
    ok = (err < params.max_reproj_px) & (X[:, 2] > 0) & (Xj[:, 2] > 0)
    if ok.sum() < params.min_inliers:
        return None
    X, Xj, ui, uj = X[ok], Xj[ok], ui[ok], uj[ok]
    # Angle at each point between the two camera centres (0 and -R^T t in camera i coordinates).
    ci = np.zeros(3)
    cj = -R.T @ t
    a = X - ci
    b = X - cj
    cosang = (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    parallax = float(np.degrees(np.median(np.arccos(np.clip(cosang, -1, 1)))))
    if parallax < params.min_parallax_deg:
        return None
    return PairGeometry(R=R, t=t, uv_i=ui, uv_j=uj, z_i=X[:, 2], z_j=Xj[:, 2],
                        inlier_ratio=float(n_inl) / max(len(keep), 1), parallax_deg=parallax,
                        reproj_px=float(np.median(err[ok])))
