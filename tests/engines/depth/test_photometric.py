import numpy as np

from app.engines.depth.photometric import PhotometricParams, photometric_depth
from tests.engines.depth.tube_scene import render_tube


def _absrel(pred, gt):
    v = (gt > 0) & (gt < 100)
    p = pred[v] * np.median(gt[v]) / np.median(pred[v])
    return float(np.mean(np.abs(p - gt[v]) / gt[v]))


def test_inverse_square_plane_is_recovered_exactly():
    # A fronto-parallel plane seen with a co-located light: I ~ cos(phi) / r^2 = z / r^3 (no texture).
    h, w = 96, 128
    K = np.array([[64.0, 0, 63.5], [0, 64.0, 47.5], [0, 0, 1]])
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    z = 30.0
    r = z * np.sqrt(x * x + y * y + 1)
    rad = 400.0 * (z / r) / r ** 2 * (z / r) ** 2  # vignetting cos^2 of the ray angle
    img = (np.clip(rad, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)
    pred, conf = photometric_depth(np.repeat(img[..., None], 3, -1), K)
    assert conf.mean() > 0.9
    assert _absrel(pred, np.full((h, w), z, np.float32)) < 0.03


def test_tube_depth_beats_constant_and_has_the_right_ordering():
    frames, depths, K, _, _ = render_tube(n_frames=1, size=(160, 128))
    pred, conf = photometric_depth(frames[0], K)
    gt = depths[0]
    assert pred.shape == gt.shape and pred.dtype == np.float32
    assert _absrel(pred, gt) < 0.6 * _absrel(np.ones_like(gt), gt)
    v = (gt > 0) & (gt < 100) & (conf > 0.5)
    assert np.corrcoef(np.log(pred[v]), np.log(gt[v]))[0, 1] > 0.8


def test_wrong_gamma_bends_the_shape():
    frames, depths, K, _, _ = render_tube(n_frames=1, size=(160, 128))
    good = _absrel(photometric_depth(frames[0], K)[0], depths[0])
    bad = _absrel(photometric_depth(frames[0], K, PhotometricParams(gamma=1.0))[0], depths[0])
    assert bad > good
