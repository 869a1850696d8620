import numpy as np
import pytest

from app.core.config import Settings
from app.engines.depth.convert import depth_pose_to_result, pointmaps_to_result
from app.engines.depth.endo3r_adapter import Endo3RDepth
from app.engines.depth.vggt_adapter import VGGTDepth, vggt_input_size
from app.engines.load import EngineUnavailable, engine_class, load_engine
from tests.engines.depth.tube_scene import render_tube


def test_catalog_paths_resolve_to_these_classes():
    assert engine_class("depth", "vggt") is VGGTDepth
    assert engine_class("depth", "endo3r") is Endo3RDepth


@pytest.mark.parametrize("cls", [VGGTDepth, Endo3RDepth])
def test_unavailable_without_their_code_with_a_plain_reason(cls, tmp_path):
    ok, why = cls.is_available()
    assert not ok and "registry" in why and "CHECKPOINT" in why
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"x")
    field = "vggt_checkpoint" if cls is VGGTDepth else "endo3r_checkpoint"
    settings = Settings(depth_engine=cls.name, **{field: ckpt})
    with pytest.raises(EngineUnavailable, match=cls.name):
        load_engine("depth", settings)


def test_vggt_input_size_is_518_wide_and_patch_aligned():
    w, h = vggt_input_size(1240, 1080)
    assert w == 518 and h % 14 == 0 and abs(h - 1080 * 518 / 1240) <= 7


@pytest.fixture(scope="module")
def tube():
    return render_tube(n_frames=4, size=(96, 80), step=2.0)


def _truth_in_ref(depths, K, poses, ref):
    h, w = depths[0].shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((h, w))], -1)
    out = []
    for d, T in zip(depths, poses, strict=True):
        Xw = (rays * d[..., None]) @ T[:3, :3].T + T[:3, 3]
        Tinv = np.linalg.inv(poses[ref])
        out.append(Xw @ Tinv[:3, :3].T + Tinv[:3, 3])
    return np.stack(out)


def test_pointmaps_become_depths_and_poses(tube):
    frames, depths, K, poses, _ = tube
    pts = _truth_in_ref(depths, K, poses, ref=0)
    conf = np.ones(pts.shape[:3]) * 5.0 + np.random.default_rng(0).random(pts.shape[:3])
    r = pointmaps_to_result(pts, conf, K, (96, 80), ref=1, engine={"name": "x", "version": "0"}, params={})
    assert r.diagnostics["registered_fraction"] == 1.0
    for i in range(4):
        v = depths[i] < 200
        assert np.median(np.abs(r.depths[i][v] - depths[i][v]) / depths[i][v]) < 1e-3
        T = np.linalg.inv(poses[1]) @ poses[i]
        assert np.allclose(r.poses[i], T, atol=1e-2 * max(1.0, np.abs(T[:3, 3]).max()))
    assert 0 <= r.confidence[0].min() and r.confidence[0].max() <= 1


def test_depth_and_extrinsics_become_reference_poses(tube):
    frames, depths, K, poses, _ = tube
    E = np.stack([np.linalg.inv(poses[0]) @ T for T in poses])  # cam i -> world (= cam 0)
    cam_from_world = np.stack([np.linalg.inv(T)[:3] for T in E])
    r = depth_pose_to_result(np.stack(depths), np.ones((4, 80, 96)), cam_from_world, K, (192, 160), ref=2,
                             engine={"name": "x", "version": "0"}, params={})
    assert r.work_scale == pytest.approx(0.5)
    assert np.allclose(r.poses[2], np.eye(4))
    assert np.allclose(r.poses[3], np.linalg.inv(poses[2]) @ poses[3], atol=1e-9)
