from __future__ import annotations

import numpy as np

from app.engines.descriptor.classical import ClassicalDescriptor, ClassicalParams, flatten_illumination
from tests.pipeline.topology.strip_video import octagon_mask, strip_texture


def views(tex: np.ndarray, xs: list[int], w: int = 160, h: int = 140) -> list[np.ndarray]:
    return [tex[4:4 + h, x:x + w].copy() for x in xs]


def test_same_place_is_closer_than_another_place_and_rows_are_unit():
    tex = strip_texture(1400, 160, seed=5)
    mask = octagon_mask(160, 140)
    xs = list(range(0, 1200, 6))
    # a flat strip has no lumen for the ring spectrum to centre on: this checks VLAD + thumbnail
    d = ClassicalDescriptor(ClassicalParams(pca_dims=64, polar_weight=0.0))
    out = d.describe(views(tex, xs), mask)
    assert out.shape[0] == len(xs) and out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    again = d.encode([d.extract(f, mask) for f in views(tex, [x + 3 for x in xs])])
    same = np.einsum("ij,ij->i", out, again)
    other = np.einsum("ij,ij->i", out, np.roll(again, 40, axis=0))
    assert np.median(same) > np.median(other) + 0.3
    top = np.argmax(again @ out.T, axis=1)
    assert (np.abs(top - np.arange(len(xs))) <= 1).mean() > 0.95   # neighbours are 6 px apart


def test_illumination_flattening_removes_a_global_light_change():
    tex = strip_texture(400, 160, seed=2)
    mask = octagon_mask(160, 140)
    d = ClassicalDescriptor()
    f = views(tex, [100])[0]
    dim = (f * 0.55).astype(np.uint8)
    a, b = d.extract(f, mask).thumb.astype(np.float32), d.extract(dim, mask).thumb.astype(np.float32)
    assert float(a @ b) > 0.97
    flat = flatten_illumination(np.full((50, 60), 80, np.uint8), np.ones((50, 60), bool), 5.0)
    assert np.allclose(flat, flat.mean(), rtol=1e-3)


def test_encode_needs_a_codebook_learnt_on_the_procedure():
    d = ClassicalDescriptor()
    import pytest

    with pytest.raises(RuntimeError, match="codebook"):
        d.encode([])


def test_ring_spectrum_ignores_the_roll_of_the_scope_around_the_lumen():
    import cv2

    from app.engines.descriptor.classical import ClassicalDescriptor

    rng = np.random.default_rng(3)
    h = w = 160
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(yy - 70, xx - 90)
    wall = cv2.GaussianBlur(rng.uniform(0, 1, (h, w)).astype(np.float32), (0, 0), 3)
    grey = np.clip(40 + 4 * r + 60 * wall, 0, 255)       # dark lumen off-centre, textured wall
    rgb = np.dstack([grey, grey * 0.6, grey * 0.5]).astype(np.uint8)
    rolled = cv2.warpAffine(rgb, cv2.getRotationMatrix2D((90.0, 70.0), 37.0, 1.0), (w, h),
                            borderMode=cv2.BORDER_REFLECT)
    other = np.roll(rgb, 40, axis=1)[:, ::-1].copy()      # another place: the lumen moved, wall differs
    d = ClassicalDescriptor()
    a, b, c = (d.extract(x, None).polar.astype(np.float32) for x in (rgb, rolled, other))
    assert np.abs(a - b).mean() < 0.5 * np.abs(a - c).mean()


def test_a_new_mask_is_used_even_when_it_takes_a_freed_masks_id():
    """The per-mask grid was keyed by id(mask): a mask freed and another allocated at its address (as
    CPython does at once) kept the first mask's grid, so a reused descriptor described the next
    procedure's frames with the previous field of view (19 of 20 tries here before the fix)."""
    import cv2

    frame = cv2.GaussianBlur(np.random.default_rng(0).integers(0, 255, (112, 128, 3), dtype=np.uint8), (0, 0), 1.5)
    stale = 0
    for _ in range(10):
        d = ClassicalDescriptor()
        first = np.ones((112, 128), bool)
        d.extract(frame, first)
        del first
        second = np.zeros((112, 128), bool)
        second[20:90, 20:100] = True
        got, want = d.extract(frame, second), ClassicalDescriptor().extract(frame, second)
        stale += got.sift.shape != want.sift.shape or not np.array_equal(got.thumb, want.thumb)
    assert stale == 0


def test_vlad_in_blocks_of_frames_is_the_vlad_of_all_frames_at_once():
    """The fit and the encoding compute VLAD rows a block of frames at a time (memory): every step is
    per frame, so any block size gives the same bits."""
    from app.engines.descriptor.classical import LocalFeatures

    rng = np.random.default_rng(1)
    feats = [LocalFeatures(rng.integers(0, 256, (int(n), 128), dtype=np.uint8), np.zeros(4, np.float16))
             for n in rng.integers(0, 60, 41)]
    centers = rng.random((16, 128)).astype(np.float32)
    whole = ClassicalDescriptor._vlad(feats, centers, frames_per_block=10 ** 6)
    for block in (1, 3, 40):
        assert np.array_equal(ClassicalDescriptor._vlad(feats, centers, frames_per_block=block), whole)
    assert whole.shape == (41, 16 * 128) and whole.dtype == np.float32


def _walk(rng: np.random.Generator, n: int, dim: int, drift: float, noise: float) -> np.ndarray:
    """Unit rows of a slowly drifting direction plus per-frame noise: frames near in time alike."""
    x = np.cumsum(rng.normal(0, drift, (n, dim)), axis=0) + rng.normal(0, noise, (n, dim))
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def test_the_ring_spectrum_share_follows_which_part_tells_places_apart():
    """The share was a constant (0.85) fitted to app.synth. Learnt, it goes to the part whose frames a
    little apart stay alike while frames far apart do not: here first one part, then the other,
    carries the place and the other is noise."""
    from app.engines.descriptor.classical import procedure_weight

    rng = np.random.default_rng(4)
    rows = np.arange(0, 1200, 2)
    place = _walk(rng, 1200, 24, 0.3, 0.5)[rows]
    noise = _walk(rng, 1200, 24, 0.0, 1.0)[rows]
    lags = (16, 32, 64)
    w_noise_polar, ev = procedure_weight(place, noise, rows, lags, 300)
    w_place_polar, _ = procedure_weight(noise, place, rows, lags, 300)
    assert w_noise_polar < 0.1 < 0.9 < w_place_polar
    assert ev["classic_separation"] > ev["polar_separation"]
    # too short to tell: an even share
    assert procedure_weight(place[:10], noise[:10], rows[:10], lags, 300)[0] == 0.5


def test_the_learnt_share_is_kept_with_the_model_and_reported():
    import cv2

    rng = np.random.default_rng(2)
    h = w = 96
    yy, xx = np.mgrid[0:h, 0:w]
    wall = cv2.GaussianBlur(rng.uniform(0, 1, (h, 4 * w)).astype(np.float32), (0, 0), 2)
    frames = []
    for k in range(200):           # a lumen drifting across a textured wall that slides by slowly
        r = np.hypot(yy - 48 - 10 * np.sin(k / 15), xx - 48)
        grey = np.clip(30 + 3 * r + 90 * wall[:, k // 3:k // 3 + w], 0, 255)
        frames.append(np.dstack([grey, grey * 0.6, grey * 0.5]).astype(np.uint8))
    d = ClassicalDescriptor(ClassicalParams(pca_dims=32))
    out = d.describe(frames)
    learnt = d.info()["learnt"]["polar_weight"]
    # the evidence it came from is reported beside it
    evidence = d.info()["learnt"]["weight_evidence"]
    assert 0.0 <= learnt <= 1.0 and {"classic_separation", "polar_separation"} <= evidence.keys()
    again = ClassicalDescriptor(ClassicalParams(pca_dims=32))
    again.load_state(d.state())
    np.testing.assert_allclose(again.encode([d.extract(f) for f in frames]), out, atol=1e-5)
