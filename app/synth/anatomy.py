"""The colon as a tube around a smooth 3D centreline: segments with their own radius and curvature,
haustral folds as a radial height field r(s, theta), closed at the cecum.

Everything is sampled on one fixed global grid (ring i at arc length i * ds, sector k at angle
2 pi k / K), so the world is one mesh: a place looks the same whenever the camera comes back."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import SEGMENTS, SynthConfig

# Share of the colon's length per segment (anatomical proportions, rectum ~15 cm ... cecum ~6 cm).
SEGMENT_SHARE = np.array([0.10, 0.26, 0.17, 0.33, 0.10, 0.04])
SEGMENT_RADIUS_MM = np.array([24.0, 16.0, 18.0, 23.0, 26.0, 30.0])
# Max curvature (1/mm) and how fast the bending plane turns (rad/mm): the sigmoid is tortuous.
SEGMENT_CURVATURE = np.array([0.008, 0.022, 0.006, 0.012, 0.006, 0.004])
SEGMENT_TWIST = np.array([0.01, 0.05, 0.01, 0.02, 0.01, 0.01])
FOLD_SPACING_MM = np.array([45.0, 16.0, 20.0, 28.0, 24.0, 30.0])
FOLD_HEIGHT = np.array([0.22, 0.30, 0.26, 0.34, 0.28, 0.18])       # share of the radius
LOBES = np.array([0.02, 0.05, 0.06, 0.14, 0.08, 0.02])              # triangular cross-section


@dataclass
class Colon:
    ds: float
    s: np.ndarray            # (n,) arc length of each ring, mm
    points: np.ndarray       # (n, 3) centreline
    tangent: np.ndarray      # (n, 3)
    normal: np.ndarray       # (n, 3) rotation-minimising frame
    binormal: np.ndarray     # (n, 3)
    theta: np.ndarray        # (K+1,) sector angles; last repeats the first (texture seam)
    radius: np.ndarray       # (n, K+1) wall radius
    base_radius: np.ndarray  # (n,) radius without folds
    segment_index: np.ndarray  # (n,) int into SEGMENTS
    segment_bounds: np.ndarray  # (7,) arc length where each segment starts, and the end
    folds: list[dict]
    vertices: np.ndarray     # (n, K+1, 3) wall vertices
    vnormals: np.ndarray     # (n, K+1, 3) unit normals pointing into the lumen

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def segment_at(self, s: np.ndarray | float) -> np.ndarray:
        idx = np.searchsorted(self.segment_bounds[1:-1], np.asarray(s), side="right")
        return idx

    def frame_at(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Centreline point, tangent, normal, binormal at arc length s (linear between rings)."""
        f = np.clip(s / self.ds, 0, len(self.s) - 1.000001)
        i = int(f)
        a = f - i
        out = []
        for arr in (self.points, self.tangent, self.normal, self.binormal):
            out.append((1 - a) * arr[i] + a * arr[i + 1])
        p, t, n, b = out
        t /= np.linalg.norm(t)
        n -= t * (n @ t)
        n /= np.linalg.norm(n)
        return p, t, n, np.cross(t, n)

    def frames_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised frame_at for an array of arc lengths: (n, 3) each."""
        f = np.clip(np.asarray(s, np.float64) / self.ds, 0, len(self.s) - 1.000001)
        i = f.astype(np.int64)
        a = (f - i)[:, None]
        p, tt, nn = ((1 - a) * arr[i] + a * arr[i + 1] for arr in (self.points, self.tangent, self.normal))
        tt = tt / np.linalg.norm(tt, axis=1, keepdims=True)
        nn = nn - tt * np.sum(nn * tt, axis=1, keepdims=True)
        nn = nn / np.linalg.norm(nn, axis=1, keepdims=True)
        return p, tt, nn, np.cross(tt, nn)

    def radius_at(self, s: float) -> float:
        f = np.clip(s / self.ds, 0, len(self.s) - 1)
        return float(np.interp(f, np.arange(len(self.s)), self.radius.min(axis=1)))


def _smooth_noise(rng: np.random.Generator, x: np.ndarray, scale: float, octaves: int = 3) -> np.ndarray:
    """Smooth deterministic noise in [-1, 1] along x (sum of random sinusoids)."""
    out = np.zeros_like(x, dtype=np.float64)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        f = (2.0 ** o) / scale * rng.uniform(0.7, 1.3)
        out += amp * np.sin(2 * np.pi * f * x + rng.uniform(0, 2 * np.pi))
        total += amp
        amp *= 0.5
    return out / total


def _blend_per_segment(values: np.ndarray, bounds: np.ndarray, s: np.ndarray, width: float) -> np.ndarray:
    """Per-segment constants made smooth across segment boundaries."""
    out = np.full_like(s, values[0], dtype=np.float64)
    for j in range(1, len(values)):
        w = np.clip((s - bounds[j]) / width + 0.5, 0, 1)
        w = w * w * (3 - 2 * w)
        out = out * (1 - w) + values[j] * w
    return out


def _layout(rng: np.random.Generator, L: float, ds: float):
    """Rings, segment bounds and the radius without folds (cecum cap included): build_colon's first
    draws, also used on their own to size a colon before building it (path.realistic_length_mm)."""
    n = int(round(L / ds)) + 1
    s = np.arange(n) * ds
    share = SEGMENT_SHARE * rng.uniform(0.85, 1.15, size=6)
    bounds = np.concatenate([[0.0], np.cumsum(share / share.sum()) * L])
    seg = np.clip(np.searchsorted(bounds[1:-1], s, side="right"), 0, 5)
    blend = max(6.0, 0.03 * L)

    base_r = _blend_per_segment(SEGMENT_RADIUS_MM * rng.uniform(0.9, 1.1, 6), bounds, s, blend)
    base_r *= 1 + 0.06 * _smooth_noise(rng, s, 80.0)
    # Short colons (test clips) keep the tube plausible: no narrower than a sixth of the length.
    base_r = np.minimum(base_r, max(12.0, L / 5.0))
    # Closed blind end at the cecum: a hemispherical cap.
    rc = base_r[-1]
    cap = s > L - rc
    base_r[cap] *= np.sqrt(np.clip(1 - ((s[cap] - (L - rc)) / rc) ** 2, 0, 1))
    return s, bounds, seg, blend, base_r


def cap_radius(base_radius: np.ndarray) -> float:
    """The radius the camera path keeps clear of the cecum's end."""
    return float(base_radius[int(0.9 * (len(base_radius) - 1))])


def build_colon(cfg: SynthConfig) -> Colon:
    rng = np.random.default_rng([cfg.seed, 1])
    L = cfg.length_mm
    ds = cfg.ring_spacing_mm
    s, bounds, seg, blend, base_r = _layout(rng, L, ds)
    n = len(s)

    # Centreline by integrating curvature in a rotation-minimising frame.
    kmax = _blend_per_segment(SEGMENT_CURVATURE, bounds, s, blend)
    # Flexures: sharp bends between sigmoid/descending (splenic side) and transverse ends.
    for j in (2, 3, 4):
        kmax += 0.02 * np.exp(-0.5 * ((s - bounds[j]) / max(6.0, 0.015 * L)) ** 2)
    kappa = kmax * (0.55 + 0.45 * _smooth_noise(rng, s, 60.0))
    kappa = np.minimum(kappa, 1.0 / (1.6 * max(base_r.max(), 1.0)))
    twist = np.cumsum(_blend_per_segment(SEGMENT_TWIST, bounds, s, blend) * (1 + _smooth_noise(rng, s, 50)) * ds)
    phi = twist + rng.uniform(0, 2 * np.pi)
    P = np.zeros((n, 3))
    T = np.zeros((n, 3))
    N = np.zeros((n, 3))
    T[0] = (0, 0, 1)
    N[0] = (1, 0, 0)
    for i in range(n - 1):
        b = np.cross(T[i], N[i])
        d = np.cos(phi[i]) * N[i] + np.sin(phi[i]) * b
        t1 = T[i] + kappa[i] * ds * d
        t1 /= np.linalg.norm(t1)
        n1 = N[i] - (N[i] @ t1) * t1
        n1 /= np.linalg.norm(n1)
        P[i + 1] = P[i] + ds * 0.5 * (T[i] + t1)
        T[i + 1], N[i + 1] = t1, n1
    B = np.cross(T, N)

    K = cfg.sectors
    theta = np.linspace(0, 2 * np.pi, K + 1)
    lobes = _blend_per_segment(LOBES, bounds, s, blend)
    lobe_phase = rng.uniform(0, 2 * np.pi)
    r = base_r[:, None] * (1 + lobes[:, None] * np.cos(3 * (theta[None, :] - lobe_phase)))

    folds = _make_folds(rng, s, bounds, seg, base_r, L)
    relief = np.zeros_like(r)
    for f in folds:
        lo = max(0, int((f["s"] - 5 * f["width"] - f["wobble"]) / ds))
        hi = min(n, int((f["s"] + 5 * f["width"] + f["wobble"]) / ds) + 2)
        if hi <= lo:
            continue
        ss = s[lo:hi, None]
        centre = f["s"] + f["wobble"] * np.sin(theta[None, :] + f["wobble_phase"])
        prof = np.exp(-0.5 * ((ss - centre) / f["width"]) ** 2)
        cover = np.clip((np.cos(theta - f["theta"]) - f["cover"]) / 0.35, 0, 1)
        cover = cover * cover * (3 - 2 * cover)
        relief[lo:hi] = np.maximum(relief[lo:hi], f["height"] * prof * cover[None, :])
    r = np.maximum(r * (1 - relief), 0.0)
    r[:, -1] = r[:, 0]

    V = (P[:, None, :] + r[..., None] * (np.cos(theta)[None, :, None] * N[:, None, :]
                                         + np.sin(theta)[None, :, None] * B[:, None, :]))
    vn = _grid_normals(V, P)
    return Colon(ds=ds, s=s, points=P, tangent=T, normal=N, binormal=B, theta=theta, radius=r,
                 base_radius=base_r, segment_index=seg, segment_bounds=bounds, folds=folds,
                 vertices=V, vnormals=vn)


def _make_folds(rng, s, bounds, seg, base_r, L) -> list[dict]:
    folds = []
    pos = bounds[0] + rng.uniform(8, 20)
    end = L - base_r[0] * 0.2 - 0.9 * SEGMENT_RADIUS_MM[-1]
    while pos < end:
        j = int(np.clip(np.searchsorted(bounds[1:-1], pos, side="right"), 0, 5))
        R = float(np.interp(pos, s, base_r))
        folds.append({
            "s": float(pos),
            "height": float(FOLD_HEIGHT[j] * rng.uniform(0.6, 1.25)),
            "width": float(rng.uniform(1.4, 2.8)),
            "theta": float(rng.uniform(0, 2 * np.pi)),
            # cover = -1: the fold rings the whole wall; 0.3: a short crescent.
            "cover": float(rng.uniform(-1.2, 0.25)),
            "wobble": float(rng.uniform(0.5, 0.25 * R)),
            "wobble_phase": float(rng.uniform(0, 2 * np.pi)),
            "segment": SEGMENTS[j],
        })
        pos += FOLD_SPACING_MM[j] * rng.uniform(0.7, 1.35)
    return folds


def _grid_normals(V: np.ndarray, P: np.ndarray) -> np.ndarray:
    ds_ = np.gradient(V, axis=0)
    # Angular derivative with wrap-around (column K repeats column 0).
    core = V[:, :-1]
    dth = np.roll(core, -1, axis=1) - np.roll(core, 1, axis=1)
    dth = np.concatenate([dth, dth[:, :1]], axis=1)
    nrm = np.cross(ds_, dth)
    inward = P[:, None, :] - V
    flip = np.sum(nrm * inward, axis=-1) < 0
    nrm[flip] *= -1
    ln = np.linalg.norm(nrm, axis=-1, keepdims=True)
    bad = ln[..., 0] < 1e-9
    nrm = nrm / np.maximum(ln, 1e-9)
    # Degenerate cap tip: point back along the centreline.
    if bad.any():
        t = np.gradient(P, axis=0)
        t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-9)
        nrm[bad] = -np.broadcast_to(t[:, None, :], nrm.shape)[bad]
    return nrm
