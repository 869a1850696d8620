"""The truth is the truth of the rendered frames: depth is the ray-cast geometry (fold edges
included) and a lesion's box is where its geometry projects."""

import numpy as np
import pytest

from app.synth import SynthConfig, render
from app.synth.renderer import _scene, build_world

# speed="fast": a 160 mm colon of normal width. At the realistic speed 160 frames make a 60 mm stub
# whose radius is capped at 12 mm; the lesions are seen close and oblique there and the rendered
# box was smaller than the projected mesh on all 13 frames checked (hidden parts of the mesh).
CFG = SynthConfig(frames=160, width=160, height=128, lesions=3, seed=5, blur_share=0.0,
                  fluid_share=0.0, bubbles_share=0.0, speed="fast")


def _ray_cast(world, i, pixels):
    """Independent check: Moller-Trumbore against every triangle in the frame's window."""
    sc = _scene(world, world.path.poses[i], float(world.path.s[i]))
    P = sc.verts[sc.tris]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    out = []
    for y, x in pixels:
        r = world.rays[y, x]
        h = np.cross(r, e2)
        a = np.einsum("ij,ij->i", e1, h)
        f = 1.0 / np.where(np.abs(a) < 1e-12, 1e-12, a)
        s = -P[:, 0]
        u = f * np.einsum("ij,ij->i", s, h)
        q = np.cross(s, e1)
        v = f * (q @ r)
        t = f * np.einsum("ij,ij->i", e2, q)
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        out.append(t[hit].min() if hit.any() else 0.0)   # ray z = 1, so t is depth
    return np.array(out)


@pytest.fixture(scope="module")
def world():
    return build_world(CFG)


def test_depth_is_the_ray_cast_surface(world):
    rng = np.random.default_rng(0)
    errs, depths = [], []
    for fr in render(CFG, [10, 70, 130]):
        ys, xs = np.nonzero(world.fov_mask)
        pick = rng.choice(len(ys), 120, replace=False)
        pix = list(zip(ys[pick], xs[pick], strict=True))
        want = _ray_cast(world, fr.index, pix)
        got = np.array([fr.depth[y, x] for y, x in pix])
        errs.append(np.abs(got - want))
        depths.append(want)
    errs, depths = np.concatenate(errs), np.concatenate(depths)
    # Most pixels are exact; a pixel whose centre misses every triangle painted near it (a far sliver)
    # shows the nearest edge point, off by under a pixel's footprint (about 1% of depth here);
    # a silhouette pixel may show the nearer side of the rim.
    assert np.mean(errs < 0.02) > 0.85, np.sort(errs)[-10:]
    assert np.mean(errs < 0.02 + 0.012 * depths) > 0.97, np.sort(errs)[-10:]


def test_depth_jumps_at_fold_edges_where_the_image_does(world):
    """Occluding fold rims: depth steps there, and the image has an edge at the same pixels."""
    hits, base = [], []
    for fr in render(CFG, range(5, 160, 15)):
        d = fr.depth.astype(np.float64)
        valid = (d > 0) & world.fov_mask
        gray = fr.rgb.astype(np.float64).mean(-1)
        dj = np.zeros_like(d, bool)
        gi = np.zeros_like(d)
        for axis in (0, 1):
            a, b = d, np.roll(d, -1, axis)
            ok = valid & np.roll(valid, -1, axis)
            jump = ok & (np.abs(a - b) > 0.25 * np.minimum(a, b)) & (np.minimum(a, b) < 60)
            dj |= jump
            gi = np.maximum(gi, np.abs(gray - np.roll(gray, -1, axis)))
        wall = (fr.object_map == 0) & np.roll(fr.object_map == 0, -1, 0) & np.roll(fr.object_map == 0, -1, 1)
        interior = valid & wall & ~dj
        hits.append(gi[dj & wall])
        base.append(gi[interior])
    hits, base = np.concatenate(hits), np.concatenate(base)
    assert len(hits) > 50, "no fold rims in view: the scene lost its folds"
    assert np.median(hits) > 3 * np.median(base)


def test_lesion_box_is_where_its_geometry_projects(world):
    K = world.intrinsics
    W, H = world.size
    mesh = world.mesh
    checked = tight = 0
    for fr in render(CFG, range(0, 160, 4)):
        R, t = fr.pose[:3, :3], fr.pose[:3, 3]
        for uid, (x0, y0, x1, y1) in fr.boxes:
            n = int(uid.rsplit("_", 1)[1])
            v = mesh.vertices[np.unique(mesh.tris[mesh.tri_object == n])]
            c = (v - t) @ R
            if (c[:, 2] < 1.0).any():
                continue                       # partly behind the camera: no finite projection box
            u = K[0, 0] * c[:, 0] / c[:, 2] + K[0, 2]
            w = K[1, 1] * c[:, 1] / c[:, 2] + K[1, 2]
            px0, py0, px1, py1 = u.min(), w.min(), u.max() + 1, w.max() + 1
            # Rendered pixels can never lie outside the projected geometry (1.5 px for the fill rule).
            assert x0 >= np.floor(px0) - 1.5 and y0 >= np.floor(py0) - 1.5
            assert x1 <= np.ceil(px1) + 1.5 and y1 <= np.ceil(py1) + 1.5
            inside = px0 > 2 and py0 > 2 and px1 < W - 2 and py1 < H - 2
            fov = world.fov_mask
            corners_in = all(fov[int(np.clip(yy, 0, H - 1)), int(np.clip(xx, 0, W - 1))]
                             for xx in (px0, px1 - 1) for yy in (py0, py1 - 1))
            if inside and corners_in:
                checked += 1
                iw = max(0.0, min(x1, px1) - max(x0, px0))
                ih = max(0.0, min(y1, py1) - max(y0, py0))
                inter = iw * ih
                iou = inter / ((x1 - x0) * (y1 - y0) + (px1 - px0) * (py1 - py0) - inter)
                tight += iou > 0.6
    assert checked >= 6
    # Mostly unoccluded in view, the box is the projected lesion; folds may hide part of it sometimes.
    assert tight / checked > 0.7, (tight, checked)
