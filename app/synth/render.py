"""Rendering one frame: a visibility buffer rasterised with OpenCV (painter's order, back faces
culled, near plane clipped), then every covered pixel solved exactly against its triangle's plane.

The depth, the lesion boxes and the shading all come from that one per-pixel solve, so the truth is
the truth of the rendered pixels: a box is the bounding box of the lesion's drawn pixels (occlusion
by folds included), and depth is the z of the surface point the pixel shows."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from .anatomy import Colon, build_colon
from .config import SEGMENTS, SynthConfig
from .lesions import Lesion, LesionMesh, build_lesion_mesh, place_lesions
from .path import CameraPath, build_path
from .texture import build_atlas

NEAR_MM = 0.5
BEHIND_MM = 40.0       # wall kept behind the camera plane: a scope turned toward the wall sees it
FADE_MM = 40.0         # the last stretch of the mesh window fades to black, as the far lumen does
SUBPIXEL_BITS = 4


@dataclass
class Shading:
    """Light and camera response. A point light at the camera: inverse-square, cosine, specular."""
    gain: float = 420.0            # radiance at 1 mm, facing; 20 mm facing gives about 1
    spec_sharp: float = 0.55
    spec_sharp_exp: float = 90.0
    spec_broad: float = 0.05
    spec_broad_exp: float = 8.0
    vignette: float = 0.45
    gamma: float = 1.6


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
    levels = [atlas]
    for _ in range(3):
        levels.append(cv2.pyrDown(levels[-1]))
    lesions = place_lesions(cfg, colon)
    mesh = build_lesion_mesh(cfg, colon, lesions)
    path = build_path(cfg, colon)
    K = intrinsics_for(cfg)
    u, v = np.meshgrid(np.arange(cfg.width, dtype=np.float64), np.arange(cfg.height, dtype=np.float64))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    n, Kp1 = colon.vertices.shape[:2]
    S = Kp1 - 1
    i = np.arange(n - 1)[:, None]
    k = np.arange(S)[None, :]
    a, b, c, d = i * Kp1 + k, (i + 1) * Kp1 + k, (i + 1) * Kp1 + k + 1, i * Kp1 + k + 1
    wall_tris = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], axis=2)
    return World(cfg=cfg, colon=colon, atlas_levels=levels, tex_mm=tex_mm, tex_per_rad=tpr,
                 lesions=lesions, mesh=mesh, path=path, intrinsics=K,
                 fov_mask=octagon_mask(cfg.width, cfg.height), rays=rays, wall_tris=wall_tris)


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
    """Visibility buffer: (H, W) index into the kept triangles (-1: none), kept triangle ids, M^-1."""
    W, H = world.size
    K = world.intrinsics
    P = sc.verts[sc.tris]                               # (T, 3, 3)
    zmin, zmax = P[..., 2].min(1), P[..., 2].max(1)
    cen = P.mean(1)
    gn = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    vn = sc.normals[sc.tris].sum(1)
    gn *= np.sign(np.sum(gn * vn, axis=1))[:, None]
    facing = np.sum(gn * (-P[:, 0]), axis=1) > 0
    keep = facing & (zmax > NEAR_MM)
    zs = np.maximum(P[..., 2], NEAR_MM)
    u = K[0, 0] * P[..., 0] / zs + K[0, 2]
    v = K[1, 1] * P[..., 1] / zs + K[1, 2]
    front = zmin >= NEAR_MM
    # Off-screen culling only where the projection is exact (all vertices in front).
    off = front & ((u.max(1) < -1) | (u.min(1) > W) | (v.max(1) < -1) | (v.min(1) > H))
    keep &= ~off
    # Per-pixel solve without a matrix inverse: with c_i the cross products of the other two vertices,
    # a ray r meets the plane at barycentrics q_i / sum(q), q_i = c_i . r, and at z = det / sum(q).
    c0 = np.cross(P[:, 1], P[:, 2])
    det = np.sum(P[:, 0] * c0, axis=1)
    scale = np.abs(P).max(axis=(1, 2)) ** 3 + 1e-12
    keep &= np.abs(det) > 1e-9 * scale
    ids = np.nonzero(keep)[0]
    order = ids[np.argsort(-np.einsum("ij,ij->i", cen[ids], cen[ids]), kind="stable")]
    Po = P[order]
    Minv = np.stack([c0[order], np.cross(Po[:, 2], Po[:, 0]), np.cross(Po[:, 0], Po[:, 1])], axis=1)
    Minv = np.concatenate([Minv, det[order][:, None, None].repeat(3, axis=2)[:, :1, :]], axis=1)
    buf = np.full((H, W), -1, np.int32)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    mult = float(1 << SUBPIXEL_BITS)
    lim = 1 << 20
    uv = np.stack([u, v], -1)[order]
    front_o = front[order]
    pts_all = np.clip(np.round(uv * mult), -lim, lim).astype(np.int32)
    fill = cv2.fillConvexPoly
    for j in range(len(order)):
        if front_o[j]:
            fill(buf, pts_all[j], j, cv2.LINE_8, SUBPIXEL_BITS)
        else:
            poly = _clip_near(P[order[j]])
            if len(poly) < 3:
                continue
            pu = fx * poly[:, 0] / poly[:, 2] + cx
            pv = fy * poly[:, 1] / poly[:, 2] + cy
            pts = np.clip(np.round(np.stack([pu, pv], -1) * mult), -lim, lim).astype(np.int32)
            fill(buf, pts, j, cv2.LINE_8, SUBPIXEL_BITS)
    return buf, order, Minv


def _remap_flat(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """cv2.remap for a flat list of coordinates (remap wants 2D maps under 32767 a side)."""
    n = len(x)
    cols = 1024
    rows = (n + cols - 1) // cols
    pad = rows * cols - n
    mx = np.concatenate([x, np.zeros(pad, np.float32)]).reshape(rows, cols)
    my = np.concatenate([y, np.zeros(pad, np.float32)]).reshape(rows, cols)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1, img.shape[2])[:n]


def _sample_atlas(world: World, s: np.ndarray, th: np.ndarray, footprint_texels: np.ndarray) -> np.ndarray:
    """Albedo at wall coordinates with a small mip chain, so far wall does not alias."""
    x = (th * world.tex_per_rad).astype(np.float32)[None, :]
    y = (s / world.tex_mm).astype(np.float32)[None, :]
    lvl = np.clip(np.log2(np.maximum(footprint_texels, 1.0)), 0, len(world.atlas_levels) - 1)
    out = np.zeros((len(s), 3), np.float32)
    lo = np.floor(lvl).astype(int)
    frac = (lvl - lo).astype(np.float32)[:, None]
    for L, img in enumerate(world.atlas_levels):
        m = (lo == L) | ((lo + 1 == L) & (frac[:, 0] > 0))
        if not m.any():
            continue
        f = 0.5 ** L
        samp = _remap_flat(img, x[0, m] * f, y[0, m] * f)
        wgt = np.where((lo[m] == L)[:, None], 1 - frac[m], frac[m])
        out[m] += samp * wgt
    return out


def render_pose(world: World, pose: np.ndarray, s_cam: float) -> dict:
    """Render one pose without degradations: rgb float (H, W, 3) in 0..1, depth, object map."""
    W, H = world.size
    sc = _scene(world, pose, s_cam)
    buf, order, Minv = rasterize(world, sc)
    mask = world.fov_mask
    pix = mask & (buf >= 0)
    tri = buf[pix]
    rays = world.rays[pix]
    Mi = Minv[tri]
    q = np.einsum("pij,pj->pi", Mi[:, :3], rays)
    qs = q.sum(1)
    t = Mi[:, 3, 0] / qs
    b = q / qs[:, None]
    vid = sc.tris[order[tri]]                            # (P, 3) vertex ids
    obj_t = sc.obj[order[tri]]
    nrm = np.einsum("pi,pij->pj", b, sc.normals[vid])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
    Pc = rays * t[:, None]
    dist = np.linalg.norm(Pc, axis=1)
    view = -Pc / dist[:, None]
    cosi = np.sum(nrm * view, axis=1)
    cosi = np.clip(np.abs(cosi), 0.0, 1.0)
    s_pix = np.einsum("pi,pi->p", b, sc.s[vid])
    wall = obj_t == 0
    albedo = np.ones((len(t), 3), np.float32)
    if (~wall).any():
        albedo[~wall] = np.einsum("pi,pij->pj", b[~wall], sc.colours[vid[~wall]])
    if wall.any():
        th = np.einsum("pi,pi->p", b[wall], sc.theta[vid[wall]])
        f = world.intrinsics[0, 0]
        foot = dist[wall] / f / np.maximum(cosi[wall], 0.25) / world.tex_mm
        albedo[wall] = _sample_atlas(world, s_pix[wall], th, foot)
    sh = world.shading
    light = sh.gain / np.maximum(dist, 1.0) ** 2
    fade = np.clip((s_cam + world.cfg.far_mm - s_pix) / FADE_MM, 0, 1)
    spec = sh.spec_sharp * cosi ** sh.spec_sharp_exp + sh.spec_broad * cosi ** sh.spec_broad_exp
    rad = (albedo * cosi[:, None] + spec[:, None]) * (light * fade)[:, None]
    rgb = np.zeros((H, W, 3), np.float32)
    rgb[pix] = rad
    depth = np.zeros((H, W), np.float32)
    depth[pix] = t.astype(np.float32)
    objmap = np.full((H, W), -1, np.int16)
    objmap[pix] = obj_t
    return {"rgb": rgb, "depth": depth, "object_map": objmap}


def tone(world: World, rad: np.ndarray) -> np.ndarray:
    """Camera response: vignetting, soft shoulder, gamma; black outside the field of view."""
    W, H = world.size
    sh = world.shading
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    r2 = ((xx - (W - 1) / 2) / (W / 2)) ** 2 + ((yy - (H - 1) / 2) / (H / 2)) ** 2
    vig = (1 - sh.vignette * np.clip(r2 / 2, 0, 1))[..., None]
    x = rad * vig
    x = 1 - np.exp(-1.4 * x)
    x = np.power(np.clip(x, 0, 1), 1 / sh.gamma)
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
