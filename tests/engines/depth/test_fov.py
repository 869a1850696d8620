"""The field-of-view rule holds for every depth engine: outside the scope's black border there is no
depth (NaN) and no confidence, whatever the engine itself wrote there."""

import numpy as np
import pytest

from app.engines.base import DepthEngine
from app.engines.depth.classical import ClassicalDepth, PhotometricOnlyDepth
from app.engines.depth.endo3r_adapter import Endo3RDepth
from app.engines.depth.vggt_adapter import VGGTDepth
from app.pipeline.local3d.fov_depth import fov_at
from tests.engines.depth.tube_scene import octagon_mask, render_tube, with_scope_border

SIZE = (160, 128)


@pytest.fixture(scope="module")
def scene():
    frames, _, K, _, _ = render_tube(n_frames=4, size=SIZE, step=2.0)
    view = octagon_mask(*SIZE)
    return frames, with_scope_border(frames, view), K, view


def _surface(S: int, h: int, w: int, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth and points of a smooth wall seen by S cameras at the same pose: defined at every pixel,
    border included, as a learned model's output is."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    z = 20.0 + 4.0 * np.sin(u / w * 3.0) + 3.0 * (v / h)
    X = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)
    return np.repeat(z[None], S, 0), np.repeat(X[None], S, 0)


def _vggt() -> VGGTDepth:
    eng = VGGTDepth(checkpoint="unused.pt")

    def run(images):
        S, h, w = images.shape[:3]
        K = np.array([[w / 2, 0, (w - 1) / 2], [0, w / 2, (h - 1) / 2], [0, 0, 1.0]])
        z, _ = _surface(S, h, w, K)
        extr = np.repeat(np.eye(4)[None, :3], S, 0)
        return z.astype(np.float32), np.full((S, h, w), 3.0, np.float32), extr

    eng._run_model = run
    return eng


def _endo3r(K_src: np.ndarray) -> Endo3RDepth:
    eng = Endo3RDepth(checkpoint="unused.pth", resolution=SIZE[0])  # input = frame size: K_src applies

    def run(images):
        S, h, w = images.shape[:3]
        _, X = _surface(S, h, w, K_src)
        conf = 2.0 + np.random.default_rng(0).random((S, h, w))
        return X.astype(np.float32), conf.astype(np.float32)

    eng._run_model = run
    return eng


ENGINES = {"classical": lambda K: ClassicalDepth(), "photometric": lambda K: PhotometricOnlyDepth(),
           "vggt": lambda K: _vggt(), "endo3r": _endo3r}


@pytest.mark.parametrize("name", list(ENGINES))
def test_no_engine_gives_depth_outside_the_field_of_view(scene, name):
    _, bordered, K, view = scene
    eng = ENGINES[name](K)
    raw = eng.estimate(bordered, None, K, ref=1)
    # What the engine writes by itself: depth on the black border too.
    assert all(np.isfinite(d[~fov_at(view, d.shape)]).mean() > 0.9 for d in raw.depths)
    res = eng.reconstruct(bordered, None, K, ref=1)
    for d, c in zip(res.depths, res.confidence, strict=True):
        outside = ~fov_at(view, d.shape)
        assert outside.mean() > 0.1
        assert np.isnan(d[outside]).all() and (c[outside] == 0).all()
        # Inside the view (a few working pixels off its edge) the engine's depth is untouched.
        inside = fov_at(octagon_mask(*SIZE, corner=0.34), d.shape)
        assert np.isfinite(d[inside]).all()
    fov = res.diagnostics["fov"]
    assert fov["border"] is True
    assert fov["masked_fraction"] == pytest.approx(1 - view.mean(), abs=0.03)
    # The depths inside the view are exactly the engine's own.
    keep = np.isfinite(res.depths[1])
    assert np.array_equal(res.depths[1][keep], raw.depths[1][keep])


def test_frames_without_a_border_are_left_exactly_as_the_engine_made_them(scene):
    frames, _, K, _ = scene
    eng = ClassicalDepth()
    raw = eng.estimate(frames, None, K, ref=1)
    res = eng.reconstruct(frames, None, K, ref=1)
    for a, b, ca, cb in zip(raw.depths, res.depths, raw.confidence, res.confidence, strict=True):
        assert np.array_equal(a, b) and np.array_equal(ca, cb) and np.isfinite(b).all()
    assert res.diagnostics["fov"] == {"border": False, "masked_fraction": 0.0}


def test_a_given_mask_is_used_and_none_means_no_border(scene):
    _, bordered, K, view = scene
    eng = _vggt()
    given = np.zeros(view.shape, bool)
    given[20:100, 30:130] = True
    res = eng.reconstruct(bordered, None, K, fov=given)
    d = res.depths[0]
    assert np.isnan(d[~fov_at(given, d.shape)]).all() and np.isfinite(d[fov_at(given, d.shape)]).all()
    assert np.isfinite(eng.reconstruct(bordered, None, K, fov=None).depths[0]).all()
    with pytest.raises(ValueError, match="fov"):
        eng.reconstruct(bordered, None, K, fov="auto")


def test_an_engine_cannot_bypass_the_rule():
    with pytest.raises(TypeError, match="estimate"):
        class Sneaky(DepthEngine):  # noqa: F841 - defining it is the test
            def reconstruct(self, frames, masks, intrinsics, ref=0, fov="detect"):
                return None

            def estimate(self, frames, masks, intrinsics, ref=0):
                return None
