import cv2
import numpy as np
import pytest

from app.engines.depth.classical import (
    ClassicalDepth,
    ClassicalDepthParams,
    PhotometricOnlyDepth,
    fit_correction,
)
from app.engines.depth.multiview import MultiViewParams, detect, two_view
from app.values import DepthResult
from tests.engines.depth.tube_scene import render_tube


def _absrel(pred, gt):
    v = (gt > 0) & (gt < 100)
    p = pred[v] * np.median(gt[v]) / np.median(pred[v])
    return float(np.mean(np.abs(p - gt[v]) / gt[v]))


@pytest.fixture(scope="module")
def tube():
    return render_tube(n_frames=8, size=(240, 192), step=1.5)


def test_two_view_pose_matches_truth(tube):
    frames, _, K, poses, _ = tube
    p = MultiViewParams()
    fa, fb = (detect(cv2.cvtColor(f, cv2.COLOR_RGB2GRAY), None, p) for f in (frames[0], frames[2]))
    g = two_view(K, fa, fb, p)
    assert g is not None
    T = np.linalg.inv(poses[2]) @ poses[0]  # camera 0 -> camera 2
    t_true = T[:3, 3] / np.linalg.norm(T[:3, 3])
    assert float(t_true @ g.t) > 0.95
    assert np.all(g.z_i > 0) and np.all(g.z_j > 0)


def test_engine_beats_photometric_only_and_registers_frames(tube):
    frames, depths, K, poses, masks = tube
    full = ClassicalDepth().reconstruct(frames, masks, K, ref=4)
    photo = PhotometricOnlyDepth().reconstruct(frames, masks, K, ref=4)
    assert isinstance(full, DepthResult)
    assert full.diagnostics["registered_fraction"] >= 0.75
    e_full = np.median([_absrel(d, g) for d, g in zip(full.depths, depths, strict=True)])
    e_photo = np.median([_absrel(d, g) for d, g in zip(photo.depths, depths, strict=True)])
    assert e_full < e_photo
    # Poses are expressed in the reference camera with the reference's depth units: the true
    # translation direction is recovered.
    T = np.linalg.inv(poses[4]) @ poses[7]
    est = full.poses[7][:3, 3]
    assert float(est @ T[:3, 3]) / (np.linalg.norm(est) * np.linalg.norm(T[:3, 3])) > 0.95
    assert np.allclose(full.poses[4], np.eye(4))


def test_correction_recovers_a_known_exponent_and_rejects_noise():
    rng = np.random.default_rng(1)
    samples = []
    for _ in range(6):
        lz = rng.uniform(-1, 1, 200)
        r2 = rng.uniform(0, 0.8, 200)
        lt = 0.7 * lz - 0.2 * r2 + rng.normal(0, 0.02, 200) + rng.normal()
        samples.append((lz, r2, lt))
    c = fit_correction(samples, ClassicalDepthParams())
    assert c.accepted and abs(c.exponent - 0.7) < 0.05 and abs(c.radial + 0.2) < 0.05
    noise = [(lz, r2, lz + rng.normal(0, 0.3, len(lz)) + 1.0) for lz, r2, _ in samples]
    assert not fit_correction(noise, ClassicalDepthParams()).accepted


def test_single_frame_is_photometric_with_identity_pose():
    frames, _, K, _, _ = render_tube(n_frames=1, size=(120, 96))
    r = ClassicalDepth().reconstruct(frames, [None], K)
    assert r.poses == [r.poses[0]] and np.allclose(r.poses[0], np.eye(4))
    assert r.depths[0].shape == (96, 120)


def test_work_resolution_and_upsampling():
    frames, _, K, _, _ = render_tube(n_frames=1, size=(400, 320))
    r = ClassicalDepth(ClassicalDepthParams(work_width=200)).reconstruct(frames, None, K)
    assert r.depths[0].shape == (160, 200) and r.work_scale == pytest.approx(0.5)
    assert r.depth_at(0, (400, 320)).shape == (320, 400)


def test_bundle_adjustment_recovers_pose_from_a_perturbed_start():
    from app.engines.depth.multiview import _bundle_adjust, _project

    rng = np.random.default_rng(0)
    K = np.array([[150.0, 0, 160], [0, 150.0, 120], [0, 0, 1]])
    X = rng.uniform([-15, -12, 15], [15, 12, 30], (200, 3))
    R = cv2.Rodrigues(np.array([0.05, -0.02, 0.03]))[0]
    t = np.array([0.8, 0.2, -0.5])
    t /= np.linalg.norm(t)
    ui = _project(K, X) + rng.normal(0, 0.3, (200, 2))
    uj = _project(K, X @ R.T + t) + rng.normal(0, 0.3, (200, 2))
    # (Gross mismatches never reach it: RANSAC and the reprojection check remove them.)
    R0 = cv2.Rodrigues(np.array([0.07, -0.01, 0.01]))[0]
    R2, t2, X2 = _bundle_adjust(K, R0, t + np.array([0.05, -0.05, 0.05]), X * 1.03, ui, uj, 30)
    assert np.linalg.norm(cv2.Rodrigues(R2 @ R.T)[0]) < 0.01
    assert float(t2 @ t) > 0.999 and abs(np.linalg.norm(t2) - 1) < 1e-9
    err = np.linalg.norm(_project(K, X2 @ R2.T + t2) - uj, axis=1)
    assert np.median(err) < 0.4
