import numpy as np
import plyfile
import pytest

from app.engines.depth.classical import ClassicalDepth, PhotometricOnlyDepth
from app.pipeline.local3d import LocalCloud, point_clouds, read_viser, reconstruct_track
from tests.engines.depth.tube_scene import render_tube


@pytest.fixture(scope="module")
def tube():
    return render_tube(n_frames=8, size=(240, 192), step=1.5)


@pytest.fixture(scope="module")
def cloud(tube):
    frames, _, K, _, masks = tube
    return reconstruct_track(frames, masks, K, ClassicalDepth(), rep_index=4, frame_indices=list(range(100, 108)))


def test_cloud_is_around_the_lesion_in_the_representative_camera(tube, cloud):
    frames, depths, K, poses, masks = tube
    assert isinstance(cloud, LocalCloud)
    assert cloud.scale == "relative" and cloud.rep_frame == 104 and cloud.frame_indices[0] == 100
    assert cloud.points.dtype == np.float32 and cloud.colors.dtype == np.uint8
    assert cloud.points.shape[0] == cloud.colors.shape[0] == cloud.confidence.shape[0] > 1000
    assert 0 <= cloud.confidence.min() and cloud.confidence.max() <= 1
    # Truth: the lesion-region surface of every frame in the representative camera, in the same
    # relative unit (median lesion depth of the representative frame = 1).
    rep_gt = depths[4][masks[4]]
    unit = float(np.median(rep_gt))
    h, w = depths[4].shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    z = depths[4]
    truth = np.stack([x * z, y * z, z], -1)[(z > 0) & (z < 100)] / unit
    from scipy.spatial import cKDTree

    d, _ = cKDTree(truth).query(cloud.points.astype(np.float64))
    # Scale alignment of the cloud: a single factor, the ratio of median depths.
    assert np.median(d) < 0.08
    assert np.median(cloud.points[:, 2]) == pytest.approx(1.0, abs=0.35)


def test_score_and_feasibility_separate_multiview_from_single_view(tube, cloud):
    frames, _, K, _, masks = tube
    assert cloud.feasible and cloud.score > 0.6
    single = reconstruct_track(frames, masks, K, PhotometricOnlyDepth(), rep_index=4)
    assert single.score < cloud.score and not single.feasible
    assert cloud.extent > 0 and np.isfinite(cloud.extent)


def test_cloud_files_round_trip(tmp_path, cloud):
    cloud.write_ply(tmp_path / "cloud.ply")
    cloud.write_viser(tmp_path / "cloud.viser")
    ply = plyfile.PlyData.read(str(tmp_path / "cloud.ply"))
    assert len(ply["vertex"]) == cloud.point_count
    clouds = point_clouds(read_viser(tmp_path / "cloud.viser"))
    (pts, cols), = clouds.values()
    assert np.array_equal(pts, cloud.points) and np.array_equal(cols, cloud.colors)
    s = cloud.summary()
    import json

    json.dumps(s)
    assert s["scale"] == "relative" and s["point_count"] == cloud.point_count


def test_bad_inputs_fail_loudly(tube):
    frames, _, K, _, masks = tube
    with pytest.raises(ValueError):
        reconstruct_track([], None, K, ClassicalDepth(), 0)
    with pytest.raises(ValueError):
        reconstruct_track(frames[:2], None, K, ClassicalDepth(), 5)
    with pytest.raises(ValueError):
        reconstruct_track(frames[:2], masks[:1], K, ClassicalDepth(), 0)


def test_write_outputs_and_default_intrinsics(tmp_path, tube):
    from app.pipeline.local3d import write_outputs

    frames, _, _, _, masks = tube
    c = reconstruct_track(frames[:3], masks[:3], None, ClassicalDepth(), rep_index=1)
    assert c.diagnostics["intrinsics_source"] == "default_intrinsics"
    paths = write_outputs(c, tmp_path / "t1")
    import json

    assert json.loads(open(paths["json"]).read())["point_count"] == c.point_count
    assert plyfile.PlyData.read(paths["ply"])["vertex"].count == c.point_count
    assert point_clouds(read_viser(paths["viser"]))
