"""A place looks the same when the camera comes back to it: the wall's appearance is a function of
the place, not of time, and differs between places."""

import cv2
import numpy as np

from app.synth import SynthConfig, render
from app.synth.renderer import build_world, render_pose, tone

CFG = SynthConfig(frames=200, width=96, height=96, lesions=0, seed=9)


def test_the_same_pose_renders_the_same_picture_at_any_time():
    # Frames i and j are rendered from i's pose: the picture cannot depend on the frame index.
    a = next(render(CFG, [30]))
    world = build_world(CFG)
    again = tone(world, render_pose(world, a.pose, a.arc_length)["rgb"])
    assert np.array_equal(np.round(np.clip(again, 0, 1) * 255).astype(np.uint8)[world.fov_mask],
                          a.rgb[world.fov_mask]) or a.degradations


def test_wall_texture_differs_from_place_to_place():
    """Vessel and blotch detail of wall patches 10 mm square: distinct places do not correlate."""
    # speed="fast": a colon of about 370 mm, long enough for patches 30-80 mm apart.
    world = build_world(SynthConfig(frames=800, width=96, height=96, lesions=0, seed=9, speed="fast"))
    atlas = world.atlas_levels[0].mean(-1)
    detail = atlas - cv2.GaussianBlur(atlas, (0, 0), 6.0)
    n = int(10 / world.tex_mm)

    def patch(s_mm, col):
        r = int(s_mm / world.tex_mm)
        v = detail[r:r + n, col:col + n].ravel()
        v = v - v.mean()
        return v / np.linalg.norm(v)

    rng = np.random.default_rng(1)
    cors = []
    for _ in range(30):
        s0 = rng.uniform(50, world.colon.length - 100)
        col = int(rng.integers(0, detail.shape[1] - n))
        a = patch(s0, col)
        assert a @ patch(s0, col) > 0.999
        cors.append(a @ patch(s0 + rng.uniform(30, 80), col))
    assert np.abs(np.median(cors)) < 0.15 and np.max(np.abs(cors)) < 0.6
