"""Two-view structure between frames of one track: SIFT matches, essential matrix (RANSAC),
triangulation and a small bundle adjustment (Levenberg-Marquardt with Schur complement, Huber) of the relative pose
and the points. The baseline has unit length: metric scale is unobservable in monocular video."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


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
    ba_max_points: int = 400  # the pose is refined on a subset; the rest are re-triangulated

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


def _proj_jac(K: np.ndarray, Xc: np.ndarray) -> np.ndarray:
    """(n, 2, 3) derivative of pixel coordinates with respect to camera coordinates."""
    x, y, z = Xc[:, 0], Xc[:, 1], Xc[:, 2]
    J = np.zeros((len(Xc), 2, 3))
    J[:, 0, 0] = K[0, 0] / z
    J[:, 0, 2] = -K[0, 0] * x / z ** 2
    J[:, 1, 1] = K[1, 1] / z
    J[:, 1, 2] = -K[1, 1] * y / z ** 2
    return J


def _skew(v: np.ndarray) -> np.ndarray:
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -v[:, 2], v[:, 1]
    S[:, 1, 0], S[:, 1, 2] = v[:, 2], -v[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -v[:, 1], v[:, 0]
    return S


def _huber_weights(r: np.ndarray, delta: float) -> np.ndarray:
    """IRLS weights per point-view from the 2-vector residual norm."""
    e = np.linalg.norm(r, axis=1)
    return np.where(e <= delta, 1.0, delta / np.maximum(e, 1e-12))


def _robust_cost(ri: np.ndarray, rj: np.ndarray, gauge: float, delta: float) -> float:
    def rho(e):
        return np.where(e <= delta, 0.5 * e * e, delta * (e - 0.5 * delta))

    return float(rho(np.linalg.norm(ri, axis=1)).sum() + rho(np.linalg.norm(rj, axis=1)).sum() + 0.5 * gauge ** 2)


def _bundle_adjust(K, R, t, X, ui, uj, iterations, delta: float = 1.0, gauge_weight: float = 10.0):
    """Refine (R, t, X) on reprojection error in both views, Huber-robust, by Levenberg-Marquardt
    with the points eliminated through the Schur complement (a 6x6 pose system per iteration).

    Written out rather than scipy.optimize.least_squares: its dense solver does an SVD of the whole
    Jacobian per step and its sparse one iterates in Python, both seconds per pair on 2 busy cores,
    while this is milliseconds. The gauge (unit baseline) is a soft constraint on |t|."""
    R = np.asarray(R, float).copy()
    t = np.asarray(t, float).ravel().copy()
    X = np.asarray(X, float).copy()
    lam = 1e-3

    def evaluate(R, t, X):
        ri = _project(K, X) - ui
        Xj = X @ R.T + t
        rj = _project(K, Xj) - uj
        g = gauge_weight * (np.linalg.norm(t) - 1.0)
        return ri, rj, Xj, g

    ri, rj, Xj, g = evaluate(R, t, X)
    cost = _robust_cost(ri, rj, g, delta)
    for _ in range(iterations):
        wi, wj = _huber_weights(ri, delta), _huber_weights(rj, delta)
        Ji = _proj_jac(K, X)  # d ri / dX
        Jc = _proj_jac(K, Xj)  # d rj / dXj
        JXj = Jc @ R  # d rj / dX
        Jp = np.concatenate([-np.einsum("nkc,ncd->nkd", Jc, _skew(Xj - t)), Jc], axis=2)  # d rj / (w, t)
        Hxx = (np.einsum("nkc,n,nkd->ncd", Ji, wi, Ji) + np.einsum("nkc,n,nkd->ncd", JXj, wj, JXj))
        Hpx = np.einsum("nkc,n,nkd->ncd", Jp, wj, JXj)  # (n, 6, 3)
        Hpp = np.einsum("nkc,n,nkd->cd", Jp, wj, Jp)
        bx = np.einsum("nkc,n,nk->nc", Ji, wi, ri) + np.einsum("nkc,n,nk->nc", JXj, wj, rj)
        bp = np.einsum("nkc,n,nk->c", Jp, wj, rj)
        gt = np.zeros(6)
        gt[3:] = gauge_weight * t / max(np.linalg.norm(t), 1e-12)
        Hpp = Hpp + np.outer(gt, gt)
        bp = bp + gt * g
        improved = False
        for _ in range(6):
            Hxx_d = Hxx + lam * (np.einsum("nii->ni", Hxx)[:, :, None] * np.eye(3) + 1e-9 * np.eye(3))
            Hpp_d = Hpp + lam * (np.diag(np.diag(Hpp)) + 1e-9 * np.eye(6))
            Hxx_inv = np.linalg.inv(Hxx_d)
            HpxHinv = np.einsum("ncd,nde->nce", Hpx, Hxx_inv)
            S = Hpp_d - np.einsum("nce,nfe->cf", HpxHinv, Hpx)
            rhs = bp - np.einsum("nce,ne->c", HpxHinv, bx)
            try:
                dp = -np.linalg.solve(S, rhs)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            dX = -np.einsum("ncd,nd->nc", Hxx_inv, bx + np.einsum("ncd,c->nd", Hpx, dp))
            R_new = cv2.Rodrigues(dp[:3])[0] @ R
            t_new, X_new = t + dp[3:], X + dX
            ri_n, rj_n, Xj_n, g_n = evaluate(R_new, t_new, X_new)
            if np.all(X_new[:, 2] > 0) and np.all(Xj_n[:, 2] > 0):
                c_new = _robust_cost(ri_n, rj_n, g_n, delta)
                if c_new < cost:
                    R, t, X, ri, rj, Xj, g = R_new, t_new, X_new, ri_n, rj_n, Xj_n, g_n
                    improved = cost - c_new > 1e-6 * cost
                    cost = c_new
                    lam = max(lam / 3.0, 1e-7)
                    break
            lam *= 5.0
        if not improved:
            break
    s = np.linalg.norm(t)
    return R, t / s, X / s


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
