import json

import cv2
import numpy as np
import pytest

from app.evaluation.depth import DepthProtocol, eval_indices, frame_metrics, overall, summarize_video
from app.evaluation.depth_c3vd import encode_depth, read_c3vd_folder


def test_protocol_metrics_by_hand():
    gt = np.array([[10.0, 20.0], [40.0, 80.0]])
    valid = np.ones_like(gt, bool)
    tiny = DepthProtocol(min_valid_pixels=1)
    m = frame_metrics(gt * 3.0, gt, valid, tiny)  # right shape, wrong scale: perfect after alignment
    assert m["absrel"] == pytest.approx(0) and m["delta125"] == 1.0 and m["scale"] == pytest.approx(1 / 3)
    pred = np.array([[10.0, 20.0], [40.0, 40.0]])
    m = frame_metrics(pred, gt, valid, tiny)
    s = np.median(gt) / np.median(pred)  # 30 / 30
    p = pred * s
    assert m["absrel"] == pytest.approx(np.mean(np.abs(p - gt) / gt))
    assert m["rmse_mm"] == pytest.approx(np.sqrt(np.mean((p - gt) ** 2)))
    assert m["delta125"] == pytest.approx(0.75)
    assert eval_indices(100, 32)[0] == 0 and eval_indices(100, 32)[-1] == 99 and len(eval_indices(100, 32)) == 32
    a = summarize_video([{"absrel": 0.1, "rmse_mm": 1, "delta125": 0.9}, {"absrel": 0.3, "rmse_mm": 3, "delta125": 0.5},
                         {"absrel": 0.2, "rmse_mm": 2, "delta125": 0.7}])
    b = summarize_video([{"absrel": 0.4, "rmse_mm": 4, "delta125": 0.3}])
    assert a["absrel"] == pytest.approx(0.2)
    assert overall({"a": a, "b": b})["absrel"] == pytest.approx(0.3)


def test_c3vd_folder_reading(tmp_path):
    # Written by hand with cv2.imwrite, exactly as the dataset names its files.
    rgb = np.zeros((8, 10, 3), np.uint8)
    rgb[..., 0] = 200
    cv2.imwrite(str(tmp_path / "0_color.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "10_color.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    d = np.full((8, 10), 32768, np.uint16)
    d[0, 0] = 65535
    cv2.imwrite(str(tmp_path / "0000_depth.tiff"), d)
    cv2.imwrite(str(tmp_path / "0010_depth.tiff"), d)
    (tmp_path / "intrinsics.json").write_text(json.dumps({"fx": 5, "fy": 6, "cx": 4.5, "cy": 3.5}))
    f = read_c3vd_folder(tmp_path)
    assert f.ids == [0, 10] and f.intrinsics[1, 1] == 6
    assert f.frame(1)[0, 0, 0] == 200
    mm, valid = f.depth_mm(1)
    assert mm[1, 1] == pytest.approx(50.0, abs=0.01) and not valid[0, 0] and valid[1, 1]
    assert encode_depth(np.array([150.0]))[0] == 65535


def test_too_few_valid_pixels_give_nan_and_are_left_out_of_the_median():
    gt = np.full((4, 4), 10.0)
    valid = np.zeros_like(gt, bool)
    m = frame_metrics(np.ones_like(gt), gt, valid)
    assert np.isnan(m["absrel"]) and m["pixels"] == 0
    s = summarize_video([m, {"absrel": 0.2, "rmse_mm": 2.0, "delta125": 0.8}])
    assert s["absrel"] == pytest.approx(0.2) and s["frames"] == 1


def test_only_field_of_view_pixels_are_scored_when_a_mask_is_given():
    from app.evaluation.depth import fov_summary

    rng = np.random.default_rng(0)
    gt = rng.uniform(20, 60, (40, 50))
    valid = np.ones_like(gt, bool)
    fov = np.zeros_like(valid)
    fov[5:35, 8:42] = True
    pred = gt * 2.0 * rng.uniform(0.9, 1.1, gt.shape)
    pred[~fov] = np.nan                      # what an engine hands back outside the view
    m = frame_metrics(pred, gt, valid, fov=fov)
    inside = frame_metrics(pred[5:35, 8:42], gt[5:35, 8:42], valid[5:35, 8:42])
    assert m == inside and m["pixels"] == fov.sum()
    # Without the mask the NaN border counts as maximally wrong: the error the FOV rule removes.
    assert frame_metrics(pred, gt, valid)["absrel"] > 3 * m["absrel"]
    # fov=None is the protocol as it always was.
    full = gt * 2.0
    assert frame_metrics(full, gt, valid, fov=None) == frame_metrics(full, gt, valid)
    with pytest.raises(ValueError, match="FOV"):
        frame_metrics(pred, gt, valid, fov=fov[:-1])
    assert fov_summary(None)["applied"] is False and fov_summary(None)["masked_fraction"] == 0.0
    s = fov_summary(fov)
    assert s["applied"] is True and s["masked_fraction"] == pytest.approx(1 - fov.mean())
