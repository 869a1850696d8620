import json

import numpy as np
import pytest

from app.cli import main
from app.evaluation.depth import frame_metrics
from app.evaluation.depth_c3vd import read_c3vd_folder, write_c3vd_folder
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


def _tube_folder(tmp_path, border: bool):
    """A C3VD-style folder whose depth covers the whole frame (as rendered or registered truth
    does), with or without the scope's black border in the colour frames."""
    from tests.engines.depth.tube_scene import octagon_mask, with_scope_border

    frames, depths, K, _, _ = render_tube(n_frames=8, size=(200, 160), step=1.5)
    view = octagon_mask(200, 160)
    if border:
        frames = with_scope_border(frames, view)
    return write_c3vd_folder(tmp_path / ("bordered" if border else "plain"), frames, depths, K), view


def _inside_fov_only(folder, fov):
    """Per frame, the engine's own prediction (no FOV rule) scored over the FOV pixels alone
    (fov None: the whole frame), and the same prediction scored over the whole frame."""
    from app.engines.depth.classical import ClassicalDepth

    fr = read_c3vd_folder(folder)
    frames = [fr.frame(i) for i in range(fr.n_frames)]
    raw = ClassicalDepth().estimate(frames, None, fr.intrinsics, ref=len(frames) // 2)
    H, W = frames[0].shape[:2]
    inside, whole = {}, {}
    for i, n in enumerate(fr.ids):
        gt, valid = fr.depth_mm(i)
        pred = raw.depth_at(i, (W, H))
        inside[n] = frame_metrics(pred, gt, valid, fov=fov)["absrel"]
        whole[n] = frame_metrics(pred, gt, valid)["absrel"]
    return inside, whole


def test_bordered_frames_are_scored_inside_the_field_of_view_only(tmp_path):
    from app.pipeline.fov import border_mask

    folder, view = _tube_folder(tmp_path, border=True)
    out = tmp_path / "out"
    assert main(["evaluate-depth", str(folder), "--out", str(out), "--frames", "8"]) == 0
    rep = json.loads((out / "metrics.json").read_text())
    fr = read_c3vd_folder(folder)
    fov = border_mask([fr.frame(i) for i in range(fr.n_frames)])
    assert fov is not None and not (fov & ~view).any() and (fov & view).sum() > 0.95 * view.sum()
    # The output says the mask was applied and how much of the frame it took out.
    meta = rep["videos"]["bordered"]["fov"]
    assert meta["applied"] is True and meta["masked_fraction"] == pytest.approx(1 - fov.mean(), abs=1e-5)
    assert rep["fov"]["videos_masked"] == ["bordered"] and rep["fov"]["invalid_outside"] == "NaN"
    assert "FOV mask applied" in (out / "metrics.md").read_text()
    # Predictions are NaN outside the view, finite inside.
    for p in sorted((out / "bordered" / "depth").glob("*_pred.npy")):
        arr = np.load(p)
        assert np.isnan(arr[~fov]).all() and np.isfinite(arr[fov]).all()
    # The protocol's AbsRel is the AbsRel inside the view alone, frame by frame and overall.
    inside, whole = _inside_fov_only(folder, fov)
    rows = {r["frame"]: r["absrel"] for r in rep["methods"]["classical"]["frames"]["bordered"]}
    assert rows == pytest.approx(inside, rel=1e-6)
    assert rep["methods"]["classical"]["overall"]["absrel"] == pytest.approx(np.median(list(inside.values())))
    # Scoring the border as well, as before, multiplies the error.
    assert np.median(list(whole.values())) > 2 * np.median(list(inside.values()))


def test_borderless_frames_are_scored_as_before(tmp_path):
    folder, _ = _tube_folder(tmp_path, border=False)
    out = tmp_path / "out"
    assert main(["evaluate-depth", str(folder), "--out", str(out), "--frames", "8"]) == 0
    rep = json.loads((out / "metrics.json").read_text())
    assert rep["videos"]["plain"]["fov"] == {"applied": False, "masked_fraction": 0.0,
                                             "reason": rep["videos"]["plain"]["fov"]["reason"]}
    assert rep["fov"]["videos_masked"] == [] and "FOV mask: not applied" in (out / "metrics.md").read_text()
    _, whole = _inside_fov_only(folder, None)
    rows = {r["frame"]: r["absrel"] for r in rep["methods"]["classical"]["frames"]["plain"]}
    assert rows == pytest.approx(whole, rel=1e-6)
    assert all(np.isfinite(np.load(p)).all() for p in (out / "plain" / "depth").glob("*_pred.npy"))


def test_the_frames_layer_3_decodes_at_working_width_are_scored_at_the_folders_size(tmp_path):
    frames, depths, K, _, _ = render_tube(n_frames=10, size=(480, 384), step=1.5)
    folder = write_c3vd_folder(tmp_path / "tube", frames, depths, K)
    out = tmp_path / "out"
    assert main(["evaluate-depth", str(folder), "--out", str(out), "--frames", "8", "--as-layer3", "working"]) == 0
    rep = json.loads((out / "metrics.json").read_text())
    assert rep["as_layer3"] == "working" and rep["videos"]["tube"]["engine_frame_size"] == [320, 256]
    assert np.load(sorted((out / "tube" / "depth").glob("*_pred.npy"))[0]).shape == (384, 480)
    m = {k: v["overall"] for k, v in rep["methods"].items()}
    assert m["classical"]["absrel"] < m["constant"]["absrel"]
