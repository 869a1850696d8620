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
