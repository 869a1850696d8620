"""Polyps on the colon wall: sessile (a dome) and pedunculated (stalk and head), each a small mesh
of its own with an id, a size and a colour."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .anatomy import Colon
from .config import SynthConfig

PALETTE = {
    "hyperaemic": (0.86, 0.30, 0.28),
    "pale": (0.93, 0.70, 0.62),
    "dark": (0.66, 0.22, 0.24),
    "yellowish": (0.90, 0.62, 0.42),
    "pink": (0.92, 0.48, 0.46),
}


@dataclass
class Lesion:
    index: int                 # 1-based; the unique id is "<video>_<index>"
    unique_id: str
    kind: str                  # "sessile" | "pedunculated"
    s: float                   # arc length of its base, mm
    theta: float               # angle of its base on the wall
    diameter_mm: float
    colour_name: str
    colour: tuple[float, float, float]
    base: np.ndarray           # (3,) world point on the wall
    normal: np.ndarray         # (3,) into the lumen
    head_centre: np.ndarray    # (3,) world centre of the dome / head
    segment: str

    def to_dict(self) -> dict:
        return {"index": self.index, "unique_id": self.unique_id, "kind": self.kind, "s_mm": self.s,
                "theta_rad": self.theta, "diameter_mm": self.diameter_mm, "colour": self.colour_name,
                "base_world": self.base.tolist(), "normal_world": self.normal.tolist(),
                "head_centre_world": self.head_centre.tolist(), "segment": self.segment}


@dataclass
class LesionMesh:
    vertices: np.ndarray   # (M, 3)
    normals: np.ndarray    # (M, 3) outward
    colours: np.ndarray    # (M, 3) albedo
    tris: np.ndarray       # (T, 3) int
    tri_object: np.ndarray  # (T,) lesion index (1-based)
    tri_s: np.ndarray      # (T,) arc length of the lesion, for windowing
    vertex_s: np.ndarray   # (M,) arc length of the lesion a vertex belongs to


def wall_point(colon: Colon, s: float, theta: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Wall position, inward normal and radius at (s, theta) by bilinear interpolation on the grid."""
    K = len(colon.theta) - 1
    fi = np.clip(s / colon.ds, 0, len(colon.s) - 1.0001)
    i = int(fi)
    a = fi - i
    fk = (theta % (2 * np.pi)) / (2 * np.pi) * K
    k = int(fk) % K
    b = fk - int(fk)
    w = [(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b]
    idx = [(i, k), (i + 1, k), (i, k + 1), (i + 1, k + 1)]
    p = sum(wi * colon.vertices[ii, kk] for wi, (ii, kk) in zip(w, idx, strict=True))
    n = sum(wi * colon.vnormals[ii, kk] for wi, (ii, kk) in zip(w, idx, strict=True))
    r = sum(wi * colon.radius[ii, kk] for wi, (ii, kk) in zip(w, idx, strict=True))
    return p, n / np.linalg.norm(n), float(r)


def place_lesions(cfg: SynthConfig, colon: Colon) -> list[Lesion]:
    rng = np.random.default_rng([cfg.seed, 3])
    L = colon.length
    lo, hi = 0.08 * L, L - colon.base_radius[int(0.9 * (len(colon.s) - 1))] - 12.0
    n = cfg.lesions
    out: list[Lesion] = []
    names = list(PALETTE)
    for j in range(n):
        if j == 1 and n >= 2:
            # A neighbour of the first lesion: both in view at once (cannot-link material for Layer 4).
            s = out[0].s + rng.uniform(8.0, 20.0) * rng.choice([-1, 1])
            theta = out[0].theta + rng.uniform(0.8, 2.0) * rng.choice([-1, 1])
        else:
            s = lo + (hi - lo) * (j + rng.uniform(0.15, 0.85)) / n
            theta = rng.uniform(0, 2 * np.pi)
        s = float(np.clip(s, lo, hi))
        theta = float(theta % (2 * np.pi))
        kind = "pedunculated" if rng.uniform() < 0.4 else "sessile"
        diam = float(rng.uniform(4.0, 12.0) if kind == "sessile" else rng.uniform(6.0, 13.0))
        cname = names[int(rng.integers(len(names)))]
        base, nrm, r_wall = wall_point(colon, s, theta)
        # A polyp stays well short of the lumen's centre, where the scope travels.
        diam = float(min(diam, 0.45 * r_wall))
        if kind == "sessile":
            head = base + nrm * (0.15 * diam)
        else:
            tilt = rng.normal(0, 0.4, 3)
            d = nrm + tilt - (tilt @ nrm) * nrm * 0.0
            d /= np.linalg.norm(d)
            if d @ nrm < 0.5:
                d = nrm
            stalk = min(rng.uniform(0.3, 0.7) * diam, 0.55 * r_wall - diam)
            head = base + d * (0.5 * diam + max(stalk, 0.25 * diam))
        seg_name = ("rectum", "sigmoid", "descending", "transverse", "ascending", "cecum")[
            int(colon.segment_at(s))]
        out.append(Lesion(index=j + 1, unique_id=f"{cfg.name}_{j + 1}", kind=kind, s=s, theta=theta,
                          diameter_mm=diam, colour_name=cname, colour=PALETTE[cname], base=base,
                          normal=nrm, head_centre=head, segment=seg_name))
    return out


def _uv_sphere(centre, radii, axis, n_lat=14, n_lon=24):
    """Ellipsoid with semi-axes radii=(lateral, along-axis), pole along axis."""
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    lat = np.linspace(0, np.pi, n_lat + 1)
    lon = np.linspace(0, 2 * np.pi, n_lon + 1)[:-1]
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    x = np.sin(la) * np.cos(lo)
    y = np.sin(la) * np.sin(lo)
    z = np.cos(la)
    a, c = radii
    pts = centre + a * (x[..., None] * u + y[..., None] * v) + c * z[..., None] * axis
    nrm = (x[..., None] * u + y[..., None] * v) / a + z[..., None] * axis / c
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    return pts.reshape(-1, 3), nrm.reshape(-1, 3), _ring_triangles(n_lat, n_lon)


def _ring_triangles(rows: int, n_lon: int) -> np.ndarray:
    """Two triangles per cell of a (rows + 1) x n_lon grid of vertices closed around its longitude."""
    tris = []
    for i in range(rows):
        for k in range(n_lon):
            k1 = (k + 1) % n_lon
            p00, p01, p10, p11 = i * n_lon + k, i * n_lon + k1, (i + 1) * n_lon + k, (i + 1) * n_lon + k1
            tris.append((p00, p10, p11))
            tris.append((p00, p11, p01))
    return np.array(tris, np.int64)


def _cylinder(p0, p1, radius, n_len=6, n_lon=16):
    axis = p1 - p0
    length = np.linalg.norm(axis)
    axis = axis / length
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    t = np.linspace(0, 1, n_len + 1)
    lon = np.linspace(0, 2 * np.pi, n_lon + 1)[:-1]
    tt, lo = np.meshgrid(t, lon, indexing="ij")
    # Flared at the base, as a stalk rising from mucosa.
    rr = radius * (1 + 0.8 * np.exp(-tt * 6))
    ring = np.cos(lo)[..., None] * u + np.sin(lo)[..., None] * v
    pts = p0 + tt[..., None] * length * axis + rr[..., None] * ring
    nrm = ring
    return pts.reshape(-1, 3), nrm.reshape(-1, 3), _ring_triangles(n_len, n_lon)


def build_lesion_mesh(cfg: SynthConfig, colon: Colon, lesions: list[Lesion]) -> LesionMesh:
    rng = np.random.default_rng([cfg.seed, 4])
    V, N, C, T, OB, S, VS = [], [], [], [], [], [], []
    offset = 0

    def add(pts, nrm, tris, lesion: Lesion, shade: float):
        nonlocal offset
        col = np.array(lesion.colour) * shade
        # Surface mottling: a fixed function of the vertex position, so it is the same on every pass.
        ph = rng.uniform(0, 2 * np.pi, 3)
        mott = 1 + 0.08 * np.sin(pts @ np.array([1.3, 0.7, 1.1]) + ph[0]) * np.sin(pts @ np.array([0.5, 1.7, 0.9]) + ph[1])
        V.append(pts)
        N.append(nrm)
        C.append(np.clip(col[None, :] * mott[:, None], 0, 1))
        T.append(tris + offset)
        OB.append(np.full(len(tris), lesion.index))
        S.append(np.full(len(tris), lesion.s))
        VS.append(np.full(len(pts), lesion.s))
        offset += len(pts)

    for les in lesions:
        d = les.diameter_mm
        if les.kind == "sessile":
            height = 0.45 * d
            centre = les.base + les.normal * (height - 0.5 * d * 0.9)
            pts, nrm, tris = _uv_sphere(centre, (0.5 * d, 0.5 * d * 0.9), les.normal)
            # Keep the part that stands out of the wall; the rest would be hidden inside it.
            h = (pts - les.base) @ les.normal
            keep = (h[tris] > -0.8).any(axis=1)
            add(pts, nrm, tris[keep], les, 1.0)
        else:
            axis = les.head_centre - les.base
            head_r = 0.5 * d
            stalk_end = les.head_centre - axis / np.linalg.norm(axis) * head_r * 0.7
            p0 = les.base - les.normal * 1.0
            pts, nrm, tris = _cylinder(p0, stalk_end, max(0.9, 0.16 * d))
            add(pts, nrm, tris, les, 1.05)
            pts, nrm, tris = _uv_sphere(les.head_centre, (head_r, head_r * 0.92), axis)
            add(pts, nrm, tris, les, 1.0)
    if not V:
        z3 = np.zeros((0, 3))
        return LesionMesh(z3, z3, z3, np.zeros((0, 3), np.int64), np.zeros(0, np.int64), np.zeros(0),
                          np.zeros(0))
    return LesionMesh(np.concatenate(V), np.concatenate(N), np.concatenate(C), np.concatenate(T),
                      np.concatenate(OB), np.concatenate(S), np.concatenate(VS))
