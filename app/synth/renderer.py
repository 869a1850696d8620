"""Rendering one frame: a visibility buffer rasterised with OpenCV (painter's order, back faces
culled, near plane clipped), then every covered pixel solved exactly against its triangle's plane.

The depth, the lesion boxes and the shading all come from that one per-pixel solve, so the truth is
the truth of the rendered pixels: a box is the bounding box of the lesion's drawn pixels (occlusion
by folds included), and depth is the z of the surface point the pixel shows."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import cv2
import numpy as np

from .anatomy import Colon, build_colon
from .config import SEGMENTS, SynthConfig
from .lesions import Lesion, LesionMesh, build_lesion_mesh, place_lesions
from .looks import look
from .path import CameraPath, build_path
from .texture import build_atlas

NEAR_MM = 0.5
BEHIND_MM = 40.0       # wall kept behind the camera plane: a scope turned toward the wall sees it
FADE_MM = 40.0         # the last stretch of the mesh window fades to black, as the far lumen does
SUBPIXEL_BITS = 4


@dataclass
class Shading:
    """Light and camera response. A point light at the camera: inverse-square, cosine, specular."""
    gain: float = 550.0            # radiance at 1 mm, facing; 23 mm facing gives about 1
    spec_sharp: float = 0.55
    spec_sharp_exp: float = 90.0
    spec_broad: float = 0.02
    spec_broad_exp: float = 8.0
    vignette: float = 0.45
    gamma: float = 1.6
    falloff: float = 2.0           # exponent of the distance in the light's fall-off


@dataclass
class RenderedFrame:
    index: int
    rgb: np.ndarray                      # (H, W, 3) uint8, degradations applied
    depth: np.ndarray                    # (H, W) float32 mm along z; 0 = no surface or outside the mask
    pose: np.ndarray                     # (4, 4) camera-to-world
    boxes: list[tuple[str, tuple[float, float, float, float]]]
    arc_length: float
    segment: str
    phase: str
    degradations: tuple[str, ...] = ()
    object_map: np.ndarray | None = None  # (H, W) int16: -1 nothing, 0 wall, n lesion n
    lesion_pixels: dict[str, int] = field(default_factory=dict)


@dataclass
class World:
    cfg: SynthConfig
    colon: Colon
    atlas_levels: list[np.ndarray]
    tex_mm: float
    tex_per_rad: float
    lesions: list[Lesion]
    mesh: LesionMesh
    path: CameraPath
    intrinsics: np.ndarray
    fov_mask: np.ndarray
    rays: np.ndarray                     # (H, W, 3) z = 1
    wall_tris: np.ndarray                # (n-1, K, 2, 3) vertex indices into the flat wall grid
    shading: Shading = field(default_factory=Shading)

    @cached_property
    def rays32(self) -> tuple[np.ndarray, np.ndarray]:
        return self.rays[..., 0].astype(np.float32), self.rays[..., 1].astype(np.float32)

    @cached_property
    def ray_len32(self) -> np.ndarray:
        return np.linalg.norm(self.rays, axis=-1).astype(np.float32)

    @cached_property
    def vignette(self) -> np.ndarray:
        W, H = self.size
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - (W - 1) / 2) / (W / 2)) ** 2 + ((yy - (H - 1) / 2) / (H / 2)) ** 2
        return (1 - self.shading.vignette * np.clip(r2 / 2, 0, 1)).astype(np.float32)

    @property
    def size(self) -> tuple[int, int]:
        return self.cfg.width, self.cfg.height


def intrinsics_for(cfg: SynthConfig) -> np.ndarray:
    f = (cfg.width / 2.0) / np.tan(np.deg2rad(cfg.fov_deg) / 2.0)
    return np.array([[f, 0.0, (cfg.width - 1) / 2.0], [0.0, f, (cfg.height - 1) / 2.0], [0.0, 0.0, 1.0]])


def octagon_mask(width: int, height: int, corner: float = 0.22) -> np.ndarray:
    """The octagonal field of view of an endoscope image: a rectangle with its corners cut."""
    c = corner * min(width, height)
    w, h = width - 1, height - 1
    pts = np.array([[c, 0], [w - c, 0], [w, c], [w, h - c], [w - c, h], [c, h], [0, h - c], [0, c]])
    m = np.zeros((height, width), np.uint8)
    cv2.fillConvexPoly(m, np.round(pts * 16).astype(np.int32), 1, cv2.LINE_8, SUBPIXEL_BITS)
    return m.astype(bool)


@lru_cache(maxsize=4)
def build_world(cfg: SynthConfig) -> World:
    colon = build_colon(cfg)
    atlas, tex_mm, tpr = build_atlas(cfg, colon)
    lesions = place_lesions(cfg, colon)
    return assemble_world(cfg, colon, atlas, tex_mm, tpr, lesions, build_lesion_mesh(cfg, colon, lesions),
                          build_path(cfg, colon))


def assemble_world(cfg: SynthConfig, colon: Colon, atlas: np.ndarray, tex_mm: float, tex_per_rad: float,
                   lesions: list[Lesion], mesh: LesionMesh, path: CameraPath, shading: Shading | None = None) -> World:
    """A world from its parts (a second examination of one colon swaps some of them: app/synth/followup.py)."""
    levels = [atlas]
    for _ in range(3):
        levels.append(cv2.pyrDown(levels[-1]))
    K = intrinsics_for(cfg)
    u, v = np.meshgrid(np.arange(cfg.width, dtype=np.float64), np.arange(cfg.height, dtype=np.float64))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    n, Kp1 = colon.vertices.shape[:2]
    S = Kp1 - 1
    i = np.arange(n - 1)[:, None]
    k = np.arange(S)[None, :]
    a, b, c, d = i * Kp1 + k, (i + 1) * Kp1 + k, (i + 1) * Kp1 + k + 1, i * Kp1 + k + 1
    wall_tris = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], axis=2)
    return World(cfg=cfg, colon=colon, atlas_levels=levels, tex_mm=tex_mm, tex_per_rad=tex_per_rad,
                 lesions=lesions, mesh=mesh, path=path, intrinsics=K,
                 fov_mask=octagon_mask(cfg.width, cfg.height), rays=rays, wall_tris=wall_tris,
                 shading=shading or shading_for(cfg.look))


def shading_for(name: str) -> Shading:
    """The look's light; the gain keeps a wall 23 mm away facing the tip as bright as with 1/d^2."""
    lk = look(name)
    base = Shading()
    return Shading(gain=base.gain * 23.0 ** (lk.falloff - 2.0), spec_sharp=lk.spec_sharp,
                   spec_sharp_exp=lk.spec_sharp_exp, spec_broad=lk.spec_broad, spec_broad_exp=base.spec_broad_exp,
                   vignette=lk.vignette, gamma=base.gamma, falloff=lk.falloff)


@dataclass
class _Scene:
    """The triangles in view for one pose, in camera coordinates."""
    verts: np.ndarray      # (V, 3)
    normals: np.ndarray    # (V, 3)
    colours: np.ndarray    # (V, 3) albedo for lesion vertices (wall uses the atlas)
    s: np.ndarray          # (V,) arc length (wall) ; lesion: its base s
    theta: np.ndarray      # (V,) wall angle
    tris: np.ndarray       # (T, 3)
    obj: np.ndarray        # (T,) 0 wall, n lesion


def _scene(world: World, pose: np.ndarray, s_cam: float) -> _Scene:
    colon, cfg = world.colon, world.cfg
    n, Kp1 = colon.vertices.shape[:2]
    i0 = int(np.clip(np.floor((s_cam - BEHIND_MM) / colon.ds), 0, n - 2))
    i1 = int(np.clip(np.ceil((s_cam + cfg.far_mm) / colon.ds), i0 + 1, n - 1))
    R, t = pose[:3, :3], pose[:3, 3]
    Vw = colon.vertices[i0:i1 + 1].reshape(-1, 3)
    Nw = colon.vnormals[i0:i1 + 1].reshape(-1, 3)
    tris = world.wall_tris[i0:i1].reshape(-1, 3) - i0 * Kp1
    s_v = np.repeat(colon.s[i0:i1 + 1], Kp1)
    th_v = np.tile(colon.theta, i1 - i0 + 1)
    obj = np.zeros(len(tris), np.int16)
    cols = np.ones((len(Vw), 3))
    m = world.mesh
    sel = (m.tri_s > s_cam - BEHIND_MM) & (m.tri_s < s_cam + cfg.far_mm)
    if sel.any():
        off = len(Vw)
        Vw = np.concatenate([Vw, m.vertices])
        Nw = np.concatenate([Nw, m.normals])
        cols = np.concatenate([cols, m.colours])
        s_v = np.concatenate([s_v, m.vertex_s])
        th_v = np.concatenate([th_v, np.zeros(len(m.vertices))])
        tris = np.concatenate([tris, m.tris[sel] + off])
        obj = np.concatenate([obj, m.tri_object[sel].astype(np.int16)])
    Vc = (Vw - t) @ R
    Nc = Nw @ R
    return _Scene(Vc, Nc, cols, s_v, th_v, tris, obj)


def _clip_near(p: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman against z >= NEAR for one triangle (3, 3) -> polygon (m, 3)."""
    out = []
    for j in range(3):
        a, b = p[j], p[(j + 1) % 3]
        ina, inb = a[2] >= NEAR_MM, b[2] >= NEAR_MM
        if ina:
            out.append(a)
        if ina != inb:
            w = (NEAR_MM - a[2]) / (b[2] - a[2])
            out.append(a + w * (b - a))
    return np.array(out)


def rasterize(world: World, sc: _Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visibility buffer: (H, W) index into the kept triangles (-1: none), kept triangle ids in
    drawing order, and their vertices (T, 3, 3) in camera coordinates."""
    W, H = world.size
    K = world.intrinsics
    P = sc.verts[sc.tris]                               # (T, 3, 3)
    zmin, zmax = P[..., 2].min(1), P[..., 2].max(1)
    gn = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    vn = sc.normals[sc.tris].sum(1)
    gn *= np.sign(np.einsum("ij,ij->i", gn, vn))[:, None]
    # Back faces never show: the wall is seen from inside, a fold's far side hides behind its near side.
    keep = (np.einsum("ij,ij->i", gn, P[:, 0]) < 0) & (zmax > NEAR_MM)
    zs = np.maximum(P[..., 2], NEAR_MM)
    u = K[0, 0] * P[..., 0] / zs + K[0, 2]
    v = K[1, 1] * P[..., 1] / zs + K[1, 2]
    front = zmin >= NEAR_MM
    # Off-screen culling only where the projection is exact (all vertices in front).
    off = front & ((u.max(1) < -1) | (u.min(1) > W) | (v.max(1) < -1) | (v.min(1) > H))
    keep &= ~off
    # Edge-on triangles (plane through the eye) cover no pixel and cannot be solved.
    det = np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2]))
    scale = np.abs(P).max(axis=(1, 2)) ** 3 + 1e-12
    keep &= np.abs(det) > 1e-9 * scale
    order = np.nonzero(keep)[0]
    Po = P[order]
    buf = _zbuffer(world, Po, u[order], v[order], front[order])
    return buf, order, Po


def _zbuffer(world: World, Po: np.ndarray, u: np.ndarray, v: np.ndarray, front: np.ndarray) -> np.ndarray:
    """Vectorised z-buffer: every (triangle, pixel-centre-inside) pair is enumerated at once and each
    pixel keeps its nearest triangle. Exact coverage (pixel centres, integer coordinates) and exact
    visibility, intersecting surfaces included (a sessile polyp's base sinks into the wall)."""
    W, H = world.size
    K = world.intrinsics
    # Triangles crossing the near plane are clipped; their pieces keep the parent's index.
    tid = np.nonzero(front)[0]
    tu, tv = u[tid], v[tid]
    pieces_t, pieces_u, pieces_v = [tid], [tu], [tv]
    for j in np.nonzero(~front)[0]:
        poly = _clip_near(Po[j])
        if len(poly) < 3:
            continue
        pu = K[0, 0] * poly[:, 0] / poly[:, 2] + K[0, 2]
        pv = K[1, 1] * poly[:, 1] / poly[:, 2] + K[1, 2]
        for k in range(1, len(poly) - 1):
            pieces_t.append(np.array([j]))
            pieces_u.append(pu[[0, k, k + 1]][None])
            pieces_v.append(pv[[0, k, k + 1]][None])
    ti = np.concatenate(pieces_t)
    U = np.concatenate(pieces_u)
    V = np.concatenate(pieces_v)
    # Scanline spans: for each (triangle, pixel row) the covered x range, then its pixel centres.
    y0 = np.clip(np.ceil(V.min(1)), 0, H).astype(np.int64)
    y1 = np.clip(np.floor(V.max(1)), -1, H - 1).astype(np.int64)
    nrow = np.maximum(y1 - y0 + 1, 0)
    rows_tri = np.repeat(np.arange(len(ti)), nrow)
    yy = (y0[rows_tri] + np.arange(len(rows_tri)) - np.repeat(np.cumsum(nrow) - nrow, nrow)).astype(np.float64)
    xl = np.full(len(yy), np.inf)
    xr = np.full(len(yy), -np.inf)
    Ur, Vr = U[rows_tri], V[rows_tri]
    for e0, e1 in ((0, 1), (1, 2), (2, 0)):
        ua, va, ub, vb = Ur[:, e0], Vr[:, e0], Ur[:, e1], Vr[:, e1]
        lo, hi = np.minimum(va, vb), np.maximum(va, vb)
        cross = (yy >= lo) & (yy <= hi) & (hi > lo)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = ua + (yy - va) * (ub - ua) / (vb - va)
        xl = np.where(cross, np.minimum(xl, x), xl)
        xr = np.where(cross, np.maximum(xr, x), xr)
    del Ur, Vr
    good = np.isfinite(xl)
    # Inclusive edges (a hair of tolerance) so that neighbouring triangles leave no crack.
    xs = np.clip(np.ceil(np.where(good, xl, 0) - 1e-7), 0, W).astype(np.int64)
    xe = np.clip(np.floor(np.where(good, xr, -1) + 1e-7), -1, W - 1).astype(np.int64)
    npx = np.where(good, np.maximum(xe - xs + 1, 0), 0)
    span = np.repeat(np.arange(len(yy)), npx)
    px = xs[span] + np.arange(len(span)) - np.repeat(np.cumsum(npx) - npx, npx)
    py = yy.astype(np.int64)[span]
    t = ti[rows_tri[span]]
    del span
    # Inverse depth is affine in pixel coordinates on a plane: 1/z = A x + B y + C per triangle.
    S = np.cross(Po[:, 1], Po[:, 2]) + np.cross(Po[:, 2], Po[:, 0]) + np.cross(Po[:, 0], Po[:, 1])
    det = np.einsum("ij,ij->i", Po[:, 0], np.cross(Po[:, 1], Po[:, 2]))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    A = S[:, 0] / (fx * det)
    B = S[:, 1] / (fy * det)
    C = (S[:, 2] - S[:, 0] * cx / fx - S[:, 1] * cy / fy) / det
    w = A[t] * px + B[t] * py + C[t]
    ok = w > 0
    z = 1.0 / w[ok]
    t, pix = t[ok], (py * W + px)[ok]
    key = (z.astype(np.float32).view(np.int32).astype(np.int64) << 32) | t.astype(np.int64)
    best = np.full(H * W, np.iinfo(np.int64).max, np.int64)
    np.minimum.at(best, pix, key)
    buf = np.where(best == np.iinfo(np.int64).max, -1, best & 0xFFFFFFFF).astype(np.int32)
    return buf.reshape(H, W)


def _attribute_planes(sc: _Scene, order: np.ndarray, Po: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per triangle, rows g such that a quantity at the pixel with ray r (z = 1) is (g . r) / (q . r).

    With c_i the cross product of the other two vertices, a ray meets the triangle's plane at
    barycentrics (c_i . r) / sum_j (c_j . r) and at depth det / sum_j (c_j . r); a vertex attribute a_i
    interpolates as (sum_i a_i c_i) . r / sum_j (c_j . r). Rows 0-2 are c_0..c_2, 3-5 the normal,
    6 arc length, 7 angle, 8-10 albedo. A last dummy triangle serves uncovered pixels (depth 0).
    Also returns the per-vertex attributes (T+1, 3, 9) with z appended, for edge pixels."""
    c = np.stack([np.cross(Po[:, 1], Po[:, 2]), np.cross(Po[:, 2], Po[:, 0]), np.cross(Po[:, 0], Po[:, 1])], 1)
    det = np.einsum("ij,ij->i", Po[:, 0], c[:, 0])
    vid = sc.tris[order]
    attrs = np.concatenate([sc.normals[vid], sc.s[vid][..., None], sc.theta[vid][..., None],
                            sc.colours[vid], Po[..., 2:3]], axis=2)     # (T, 3 vertices, 9)
    G = np.concatenate([c, np.einsum("tva,tvj->taj", attrs[..., :8], c)], axis=1)
    G = np.concatenate([G, np.zeros((1, 11, 3))], axis=0)
    G[-1, 0] = (0.0, 0.0, 1.0)
    det = np.concatenate([det, [0.0]])
    attrs = np.concatenate([attrs, np.zeros((1, 3, 9))], axis=0)
    return G.astype(np.float32), det.astype(np.float32), attrs.astype(np.float32)


def _fix_edge_pixels(world: World, out: np.ndarray, tri: np.ndarray, G: np.ndarray, det: np.ndarray,
                     vattr: np.ndarray, a: np.ndarray, depth: np.ndarray) -> None:
    """Re-solve the pixels flagged in `out` in place (tri, attribute planes a[3:], depth)."""
    H, W = tri.shape
    ys, xs = np.nonzero(out)
    pad = np.pad(tri, 1, mode="edge")
    cand = np.stack([pad[ys + 1 + dy, xs + 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)], 1)  # (n, 9)
    r = world.rays[ys, xs]                                                  # (n, 3) float64
    C = G[cand, :3].astype(np.float64)                                      # (n, 9, 3, 3)
    q = np.einsum("nkij,nj->nki", C, r)
    qs = q.sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        b = q / qs[..., None]
        z = det[cand] / qs
    ok = (b.min(-1) >= -1e-6) & (z > 0) & (cand < len(det) - 1)
    z = np.where(ok, z, np.inf)
    best = np.argmin(z, axis=1)
    found = np.isfinite(z[np.arange(len(ys)), best])
    chosen = np.where(found, cand[np.arange(len(ys)), best], tri[ys, xs])
    bb = np.where(found[:, None], b[np.arange(len(ys)), best], q[:, 4] / qs[:, 4, None])
    bb = np.clip(bb, 0, None)
    bb /= bb.sum(-1, keepdims=True)
    vals = np.einsum("nv,nva->na", bb.astype(np.float32), vattr[chosen])
    tri[ys, xs] = chosen
    for k in range(8):
        a[3 + k][ys, xs] = vals[:, k]
    depth[ys, xs] = vals[:, 8]


def _sample_atlas(world: World, s: np.ndarray, th: np.ndarray, footprint_texels: np.ndarray) -> np.ndarray:
    """Albedo at wall coordinates (dense (H, W) maps) with a small mip chain against aliasing."""
    x = (th * world.tex_per_rad).astype(np.float32)
    y = (s / world.tex_mm).astype(np.float32)
    lvl = np.clip(np.log2(np.maximum(footprint_texels, 1.0)), 0, len(world.atlas_levels) - 1)
    out = np.zeros(s.shape + (3,), np.float32)
    for L, img in enumerate(world.atlas_levels):
        w = np.clip(1.0 - np.abs(lvl - L), 0, 1).astype(np.float32)
        if not (w > 0).any():
            continue
        f = np.float32(0.5 ** L)
        samp = cv2.remap(img, x * f, y * f, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        out += samp * w[..., None]
    return out


def render_pose(world: World, pose: np.ndarray, s_cam: float) -> dict:
    """Render one pose without degradations: radiance (H, W, 3) float32, depth, object map."""
    sc = _scene(world, pose, s_cam)
    buf, order, Po = rasterize(world, sc)
    buf[~world.fov_mask] = -1
    G, det, vattr = _attribute_planes(sc, order, Po)
    tri = np.where(buf >= 0, buf, len(order))
    obj_t = np.concatenate([sc.obj[order], [-1]]).astype(np.int16)
    obj = obj_t[tri]
    rx, ry = world.rays32
    # Planar layout: one contiguous (H, W) array per quantity; gathers from small per-triangle tables.
    Gt = np.ascontiguousarray(G.transpose(1, 2, 0))       # (11, 3, T+1)

    def plane(k: int) -> np.ndarray:
        g = Gt[k]
        return np.take(g[0], tri) * rx + np.take(g[1], tri) * ry + np.take(g[2], tri)

    q0, q1, q2 = plane(0), plane(1), plane(2)
    inv = np.float32(1.0) / (q0 + q1 + q2)
    depth = np.take(det, tri) * inv
    a = np.zeros((11,) + tri.shape, np.float32)
    for k in (3, 4, 5, 6, 7):
        a[k] = plane(k) * inv
    lesion_px = obj > 0
    if lesion_px.any():
        tl = tri[lesion_px]
        for k in (8, 9, 10):
            g = Gt[k]
            a[k][lesion_px] = (g[0][tl] * rx[lesion_px] + g[1][tl] * ry[lesion_px] + g[2][tl]) * inv[lesion_px]
    # Coverage is by pixel centre, so barycentrics are >= 0 up to rounding; a pixel off its triangle
    # by more (float32 cancellation on a sliver) is re-solved from its neighbourhood.
    bmin = np.minimum(np.minimum(q0, q1), q2) * inv
    out = (bmin < -1e-5) & (obj >= 0)
    if out.any():
        _fix_edge_pixels(world, out, tri, G, det, vattr, a, depth)
        obj = obj_t[tri]
    depth[obj < 0] = 0.0
    nx, ny, nz = a[3], a[4], a[5]
    nlen = np.sqrt(nx * nx + ny * ny + nz * nz)
    np.maximum(nlen, np.float32(1e-6), out=nlen)
    s_pix = a[6]
    # Light at the eye: the cosine of incidence is the cosine of view; distance, not z, for fall-off.
    rlen = world.ray_len32
    dist = depth * rlen
    cosi = np.abs(nx * rx + ny * ry + nz) / (rlen * nlen)
    np.clip(cosi, 0.0, 1.0, out=cosi)
    wall = obj == 0
    f = np.float32(world.intrinsics[0, 0])
    foot = dist * rlen / f / np.maximum(cosi, np.float32(0.25)) / np.float32(world.tex_mm)
    tex = _sample_atlas(world, s_pix, a[7], foot)         # (H, W, 3)
    sh = world.shading
    near = np.maximum(dist, np.float32(1.0))
    light = np.float32(sh.gain) / (near ** 2 if sh.falloff == 2.0 else near ** np.float32(sh.falloff))
    fade = np.clip((s_cam + world.cfg.far_mm - s_pix) / np.float32(FADE_MM), 0, 1)
    fade[~wall] = 1.0
    c2 = cosi * cosi
    c8 = c2 * c2
    c8 *= c8
    spec = np.float32(sh.spec_broad) * c8 + np.float32(sh.spec_sharp) * np.power(cosi, np.float32(sh.spec_sharp_exp))
    lf = light * fade
    lf[obj < 0] = 0.0
    rad = np.empty(tri.shape + (3,), np.float32)
    for c in range(3):
        alb = np.where(wall, tex[..., c], np.clip(a[8 + c], 0, 1))
        rad[..., c] = (alb * cosi + spec) * lf
    return {"rgb": rad, "depth": depth.astype(np.float32), "object_map": obj}


def tone(world: World, rad: np.ndarray) -> np.ndarray:
    """Camera response: vignetting, soft shoulder, gamma; black outside the field of view."""
    sh = world.shading
    x = rad * world.vignette[..., None]
    # Compress on the brightest channel, keeping hue: near mucosa stays red instead of washing pink.
    peak = np.maximum(np.maximum(np.maximum(x[..., 0], x[..., 1]), x[..., 2]), np.float32(1e-6))[..., None]
    x = x * ((1 - np.exp(np.float32(-1.4) * peak)) / peak)
    x = np.power(np.clip(x, 0, 1), np.float32(1 / sh.gamma))
    x[~world.fov_mask] = 0
    return x


def boxes_from_objects(world: World, objmap: np.ndarray) -> tuple[list, dict]:
    boxes, counts = [], {}
    present = np.unique(objmap[objmap > 0])
    for idx in present:
        ys, xs = np.nonzero(objmap == idx)
        les = world.lesions[int(idx) - 1]
        counts[les.unique_id] = int(len(xs))
        if len(xs) < world.cfg.min_box_pixels:
            continue
        boxes.append((les.unique_id, (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))))
    return boxes, counts


def render_frame(world: World, i: int) -> RenderedFrame:
    from .degrade import degradations_for, degrade

    path = world.path
    pose = path.poses[i]
    out = render_pose(world, pose, float(path.s[i]))
    rgb = tone(world, out["rgb"])
    kinds = degradations_for(world, i)
    if kinds:
        rgb = degrade(world, i, rgb, kinds)
    rgb8 = np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)
    rgb8[~world.fov_mask] = 0
    boxes, counts = boxes_from_objects(world, out["object_map"])
    seg = SEGMENTS[int(world.colon.segment_at(float(path.s[i])))]
    return RenderedFrame(index=i, rgb=rgb8, depth=out["depth"], pose=pose.copy(), boxes=boxes,
                         arc_length=float(path.s[i]), segment=seg, phase=str(path.phase[i]),
                         degradations=kinds, object_map=out["object_map"], lesion_pixels=counts)


def render(cfg: SynthConfig, frames: range | list[int] | None = None) -> Iterator[RenderedFrame]:
    """In-memory frames with their truth, no files: for tests and for writers."""
    world = build_world(cfg)
    for i in (frames if frames is not None else range(cfg.frames)):
        yield render_frame(world, i)
