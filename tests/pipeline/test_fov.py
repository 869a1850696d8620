from __future__ import annotations

import numpy as np

from app.pipeline.fov import FovParams, detect_fov
from tests.pipeline.topology.strip_video import octagon_mask


def frames_with(mask: np.ndarray, n: int = 30, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        f = rng.integers(30, 220, (*mask.shape, 3), dtype=np.uint8)
        f[120:150, 100:140] = 3                # a dark lumen inside the view must not punch a hole
        f[~mask] = rng.integers(0, 6, (int((~mask).sum()), 3), dtype=np.uint8)
        out.append(f)
    return out


def test_octagonal_view_is_found_and_kept_off_its_rim():
    truth = octagon_mask(256, 224)
    fov = detect_fov(frames_with(truth), FovParams(erode_fraction=0.02))
    m = fov.mask
    assert not (m & ~truth).any()              # never outside the real view
    iou = (m & truth).sum() / (m | truth).sum()
    assert iou > 0.9
    assert m[135, 120]                         # the dark lumen stays inside
    assert not fov.full_frame and 0.6 < fov.area_fraction < 0.85


def test_frames_without_a_border_give_the_full_frame():
    full = np.ones((120, 160), bool)
    fov = detect_fov(frames_with(full, n=5))
    assert fov.full_frame and fov.mask.all()


def test_an_all_black_opening_does_not_invent_a_shape():
    black = [np.zeros((60, 80, 3), np.uint8) for _ in range(5)]
    assert detect_fov(black).mask.all()


def test_border_mask_is_the_octagon_for_bordered_frames_and_none_without_a_border():
    from app.pipeline.fov import border_mask

    truth = octagon_mask(256, 224)
    m = border_mask(frames_with(truth, n=8))
    assert m is not None and m.shape == truth.shape
    assert not (m & ~truth).any()
    assert (m & truth).sum() / truth.sum() > 0.97     # only a thin rim is eroded for depth
    assert border_mask(frames_with(np.ones((120, 160), bool), n=3)) is None
    # Detection on downscaled frames gives the mask at the frames' own size.
    small = border_mask(frames_with(truth, n=8), max_width=128)
    assert small.shape == truth.shape and (small ^ m).mean() < 0.02


def test_a_dark_lumen_at_the_rim_is_view_and_a_dark_region_at_an_edge_is_no_border():
    from app.pipeline.fov import border_mask

    truth = octagon_mask(256, 224)
    frames = frames_with(truth, n=6)
    for f in frames:
        f[60:130, 0:40] = 2                    # the lumen, dark in every frame, at the left rim of the view
    m = border_mask(frames)
    assert m is not None and m[100, 20] and not (m & ~truth).any()
    # No border, but a dark lumen in a corner of every frame: not a border.
    full = frames_with(np.ones((120, 160), bool), n=4)
    for f in full:
        f[:50, :60] = 1
    assert detect_fov(full).area_fraction < 0.985      # Layer 1's detector alone takes it for one
    assert border_mask(full) is None
