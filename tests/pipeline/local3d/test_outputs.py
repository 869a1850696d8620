import numpy as np
import plyfile

from app.pipeline.local3d.intrinsics import default_intrinsics, scale_intrinsics
from app.pipeline.local3d.ply import write_ply
from app.pipeline.local3d.viser_scene import CLOUD_NAME, point_clouds, read_viser, write_viser


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)).astype(np.float32), rng.integers(0, 256, (n, 3)).astype(np.uint8)


def test_ply_loads_with_plyfile_and_says_scale_is_relative(tmp_path):
    pts, col = _cloud()
    conf = np.linspace(0, 1, len(pts)).astype(np.float32)
    path = write_ply(tmp_path / "c.ply", pts, col, confidence=conf)
    ply = plyfile.PlyData.read(str(path))
    v = ply["vertex"]
    assert len(v) == len(pts) and ply.byte_order == "<"
    assert np.array_equal(np.stack([v["x"], v["y"], v["z"]], 1), pts)
    assert np.array_equal(np.stack([v["red"], v["green"], v["blue"]], 1), col)
    assert np.allclose(v["confidence"], conf)
    assert v["x"].dtype == np.float32 and v["red"].dtype == np.uint8
    assert any("relative" in c for c in ply.comments)


def test_viser_file_decodes_to_the_same_point_cloud(tmp_path):
    pts, col = _cloud(300, seed=3)
    path = write_viser(tmp_path / "c.viser", pts, col)
    scene = read_viser(path)
    assert scene["viserVersion"]
    clouds = point_clouds(scene)
    assert CLOUD_NAME in clouds
    p, c = clouds[CLOUD_NAME]
    assert np.array_equal(p, pts) and np.array_equal(c, col)


def test_default_intrinsics_is_a_centred_90_degree_pinhole():
    K = default_intrinsics(1240, 1080)
    assert K[0, 0] == K[1, 1] and abs(K[0, 0] - 620) < 1e-9
    assert (K[0, 2], K[1, 2]) == (619.5, 539.5)
    K2 = scale_intrinsics(K, 0.25)
    assert abs(K2[0, 0] - 155) < 1e-9 and abs(K2[0, 2] - 154.5) < 1e-9
