import json

import numpy as np
import pytest

from app.cli import main
from app.pipeline.evaluate.depth import frame_metrics
from app.pipeline.evaluate.depth_c3vd import read_c3vd_folder, write_c3vd_folder
from tests.engines.depth.tube_scene import render_tube


def test_evaluate_depth_command_writes_depths_and_beats_both_baselines(tmp_path, capsys):
    frames, depths, K, _, _ = render_tube(n_frames=10, size=(200, 160), step=1.5)
    folder = write_c3vd_folder(tmp_path / "tube", frames, depths, K)
    out = tmp_path / "out"
    assert main(["evaluate-depth", str(folder), "--out", str(out), "--frames", "8"]) == 0
    rep = json.loads((out / "metrics.json").read_text())
    assert (out / "metrics.md").read_text().count("| classical |") == 2
    preds = sorted((out / "tube" / "depth").glob("*_pred.npy"))
    assert len(preds) == 8
    arr = np.load(preds[0])
    assert arr.dtype == np.float32 and arr.shape == (160, 200)
    # The files are the predictions the metrics were computed from.
    fr = read_c3vd_folder(folder)
    frame_id = int(preds[0].name.split("_")[0])
    gt, valid = fr.depth_mm(fr.ids.index(frame_id))
    row = next(r for r in rep["methods"]["classical"]["frames"]["tube"] if r["frame"] == frame_id)
    assert frame_metrics(arr, gt, valid)["absrel"] == pytest.approx(row["absrel"], rel=1e-6)
    m = {k: v["overall"] for k, v in rep["methods"].items()}
    for base in ("constant", "photometric_only"):
        assert m["classical"]["absrel"] < m[base]["absrel"]
        assert m["classical"]["delta125"] > m[base]["delta125"]
    assert "classical" in capsys.readouterr().out


def test_evaluate_depth_on_a_missing_folder_is_a_clean_error(tmp_path, capsys):
    assert main(["evaluate-depth", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_synthetic_procedure_goes_through_the_c3vd_path(tmp_path):
    from app.synth import SynthConfig, generate

    truth = generate(SynthConfig(frames=40, width=128, height=112, lesions=1, seed=3), tmp_path / "syn")
    out = tmp_path / "out"
    assert main(["evaluate-depth", str(tmp_path / "syn"), "--out", str(out), "--frames", "6"]) == 0
    gt = read_c3vd_folder(out / "gt" / "syn")
    assert len(gt.ids) == 6 and gt.ids[0] == 0 and gt.ids[-1] == 39
    assert np.allclose(gt.intrinsics, truth.intrinsics)
    mm, valid = gt.depth_mm(2)
    d = truth.depth(gt.ids[2])
    ok = valid & (d < 100)
    assert ok.any() and np.allclose(mm[ok], d[ok], atol=0.01)
    rep = json.loads((out / "metrics.json").read_text())
    assert set(rep["methods"]) == {"classical", "photometric_only", "constant"}
    assert rep["videos"]["syn"]["folder"] == str(tmp_path / "syn")
