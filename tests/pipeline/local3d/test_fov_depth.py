"""Layer 3 and the scope's black border: no depth and no point outside the field of view."""

import numpy as np
import plyfile
import pytest

from app.engines.base import DepthEngine
from app.pipeline.local3d import (
    DepthResult,
    point_clouds,
    read_viser,
    reconstruct_track,
    restrict_to_fov,
    write_outputs,
)
from app.pipeline.local3d.intrinsics import scale_intrinsics
from tests.engines.depth.tube_scene import octagon_mask, render_tube, with_scope_border

SIZE = (200, 160)


class EverywhereDepth(DepthEngine):
    """A stand-in for a learned engine: confident depth at every pixel, border included, working at
    half the frame size, every frame at the reference pose."""

    name = "everywhere"

    def estimate(self, frames, masks, intrinsics, ref=0):
        H, W = frames[0].shape[:2]
        h, w = H // 2, W // 2
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        z = (10.0 + 2.0 * np.sin(u / 9.0) + v / h).astype(np.float32)
        return DepthResult(depths=[z.copy() for _ in frames], confidence=[np.ones((h, w), np.float32) for _ in frames],
                           poses=[np.eye(4) for _ in frames], intrinsics=scale_intrinsics(intrinsics, w / W),
                           work_scale=w / W, ref=ref, engine=self.info(),
                           diagnostics={"frames": len(frames), "registered_fraction": 1.0})


@pytest.fixture(scope="module")
def bordered():
    frames, _, K, _, _ = render_tube(n_frames=3, size=SIZE, step=1.5)
    view = octagon_mask(*SIZE)
    return with_scope_border(frames, view), K, view


def _pixels(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Source pixel (rounded) of each point in the representative camera."""
    u = np.round(points[:, 0] / points[:, 2] * K[0, 0] + K[0, 2]).astype(int)
    v = np.round(points[:, 1] / points[:, 2] * K[1, 1] + K[1, 2]).astype(int)
    return u, v


def _outside_share(points: np.ndarray, K: np.ndarray, view: np.ndarray) -> float:
    u, v = _pixels(points, K)
    h, w = view.shape
    assert ((u >= 0) & (u < w) & (v >= 0) & (v < h)).all()
    return float((~view[v, u]).mean())


def test_cloud_and_its_files_hold_no_point_from_outside_the_view(tmp_path, bordered):
    frames, K, view = bordered
    lesion = [np.ones(view.shape, bool) for _ in frames]  # a region that spans the whole frame
    cloud = reconstruct_track(frames, lesion, K, EverywhereDepth(), rep_index=1)
    assert cloud.point_count > 500
    assert _outside_share(cloud.points, K, view) == 0.0
    assert cloud.diagnostics["fov"]["border"] is True
    assert cloud.diagnostics["fov"]["masked_fraction"] == pytest.approx(1 - view.mean(), abs=0.03)
    assert all(np.isnan(d[~octagon_mask(d.shape[1], d.shape[0], corner=0.26)]).all() for d in cloud.depths)
    paths = write_outputs(cloud, tmp_path / "t1")
    ply = plyfile.PlyData.read(paths["ply"])["vertex"]
    ply_points = np.stack([ply["x"], ply["y"], ply["z"]], 1)
    assert len(ply_points) == cloud.point_count and _outside_share(ply_points, K, view) == 0.0
    (viser_points, _), = point_clouds(read_viser(paths["viser"])).values()
    assert len(viser_points) == cloud.point_count and _outside_share(viser_points, K, view) == 0.0
    # Without the rule (the caller says the frames have no border) the corners are full of points.
    unmasked = reconstruct_track(frames, lesion, K, EverywhereDepth(), rep_index=1, fov=None)
    assert _outside_share(unmasked.points, K, view) > 0.05


def test_restrict_to_fov_resizes_the_mask_to_the_working_resolution():
    res = DepthResult(depths=[np.ones((40, 50), np.float32)], confidence=[np.ones((40, 50), np.float32)],
                      poses=[np.eye(4)], intrinsics=np.eye(3), work_scale=0.5)
    fov = np.zeros((80, 100), bool)
    fov[:, :50] = True  # the left half of the source frame
    out = restrict_to_fov(res, fov)
    assert np.isnan(out.depths[0][:, 25:]).all() and (out.depths[0][:, :25] == 1).all()
    assert (out.confidence[0][:, 25:] == 0).all() and (out.confidence[0][:, :25] == 1).all()
    assert out.diagnostics["fov"]["masked_fraction"] == pytest.approx(0.5)
    assert (res.depths[0] == 1).all()  # the engine's own result is not modified
    same = restrict_to_fov(res, None)
    assert same.depths[0] is res.depths[0] and same.diagnostics["fov"]["border"] is False


def test_depth_at_keeps_nan_outside_the_view_and_out_of_it():
    d = np.full((20, 20), 3.0, np.float32)
    d[:, 10:] = np.nan
    res = DepthResult(depths=[d], confidence=[np.ones_like(d)], poses=[np.eye(4)], intrinsics=np.eye(3),
                      work_scale=0.25)
    up = res.depth_at(0, (80, 80))
    # Inside, no NaN bleeds in and the value is unchanged; far outside, it stays NaN.
    assert np.allclose(up[:, :40], 3.0) and np.isnan(up[:, 44:]).all()
    plain = DepthResult(depths=[np.arange(400, dtype=np.float32).reshape(20, 20)], confidence=[d], poses=[None],
                        intrinsics=np.eye(3), work_scale=0.25)
    import cv2

    assert np.array_equal(plain.depth_at(0, (80, 80)),
                          cv2.resize(plain.depths[0], (80, 80), interpolation=cv2.INTER_LINEAR))
