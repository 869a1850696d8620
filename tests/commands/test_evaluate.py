import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.evaluation.report import (
    EvaluationParams,
    GroundTruth,
    identity_section,
    markdown_identity,
    markdown_quality,
    markdown_tracking,
    quality_section,
    track_lesions,
    tracking_section,
)

TABLES = ("revisit", "tracking", "identity", "depth", "quality")
FIGURES = ("assignment", "node_growth", "variant_sweep", "threshold_grid", "score_distributions",
           "depth_metrics", "quality_flags")


# ---- fast: sections on hand-made documents ---------------------------------------------------------------

def _gt(frames: int = 20) -> GroundTruth:
    # Lesion A visible in frames 0-9 at the left, lesion B in frames 12-19 at the right.
    boxes = {i: ([("A", (10.0, 10.0, 30.0, 30.0))] if i < 10 else [])
             + ([("B", (60.0, 10.0, 80.0, 30.0))] if i >= 12 else []) for i in range(frames)}
    return GroundTruth(arc_length=np.linspace(0, 100, frames), boxes=boxes, lesion_ids=["A", "B"],
                       frame_count=frames)


def _track(tid: int, frames: range, box, flags=(), prompt_box=None) -> dict:
    fr = [{"frame": f, "box": list(box), "score": 1.0, "outside": False} for f in frames]
    return {"id": tid, "prompt": {"frame": frames[0], "box": list(prompt_box or box)}, "frames": fr,
            "first": frames[0], "last": frames[-1], "quality": {"flags": list(flags), "local3d": None}}


def _pair(a, b, score, cannot=None):
    return {"a": a, "b": b, "score": score, "components": {"appearance": score, "node": None, "temporal": 0.0},
            "proposal": "review", "reason": "", "cannot_link_frame": cannot}


def test_tracking_attributes_tracks_by_overlap_and_counts_drift():
    gt = _gt()
    tracks = {"stride": 1, "tracks": [
        _track(1, range(0, 10), (10, 10, 30, 30)),          # exactly lesion A
        _track(2, range(12, 20), (65, 10, 85, 30)),         # shifted on lesion B
        _track(3, range(8, 14), (10, 10, 30, 30)),          # A, then 4 frames after A left view
    ]}
    sec = tracking_section(tracks, gt)
    assert track_lesions(sec) == {1: "A", 2: "B", 3: "A"}
    assert sec["drift_frames"] == 4
    assert sec["tracks_per_lesion"] == {"A": 2, "B": 1}
    assert sec["coverage"] == {"A": [1.0], "B": [1.0]}
    iou_b = 15 * 20 / (25 * 20)
    expected = (10 * 1.0 + 8 * iou_b + 2 * 1.0 + 4 * 0.0) / 24
    assert sec["mean_iou"] == pytest.approx(expected, abs=1e-4)
    assert sec["outside_gt_fraction"] == pytest.approx(4 / 24, abs=1e-4)
    assert sec["attribution_differs_from_prompt"] == 0
    # Track 3 alone covers 2 of lesion A's 10 visible frames from its prompt frame on.
    assert [p["seeded_appearance_coverage"] for p in sec["per_track"]] == [1.0, 1.0, 0.2]
    assert sec["appearance_runs"]["B"] == [{"first": 12, "last": 19, "frames": 8, "covered": 1.0}]
    assert "| 3 | 24 |" in markdown_tracking(sec)


def test_identity_grid_on_stored_scores_with_gt_from_overlap():
    lesion_of = {1: "A", 2: "B", 3: "A", 4: "B"}
    doc = {"params": {"merge_threshold": 0.5, "reject_threshold": 0.35},
           "pairs": [_pair(1, 3, 0.8), _pair(2, 4, 0.47), _pair(1, 2, 0.41), _pair(3, 4, 0.2),
                     _pair(1, 4, 0.9, cannot=5), _pair(2, 3, 0.3)],
           "lesions": [{"lesion_id": t, "tracks": [t]} for t in (1, 2, 3, 4)]}
    sec = identity_section(doc, lesion_of, EvaluationParams())
    rows = {r["threshold"]: r for r in sec["table"]}
    assert [r["threshold"] for r in sec["table"]] == [0.75, 0.5, 0.45, 0.4]
    assert rows[0.75]["merged"] == 1 and rows[0.75]["purity"] == 1.0 and rows[0.75]["recall"] == 0.5
    assert rows[0.45]["merged"] == 2 and rows[0.45]["recall"] == 1.0 and rows[0.45]["gt_mixed_clusters"] == 0
    # At 0.40 the A/B pair 1-2 passes the threshold, but joining {1, 3} with {2, 4} would put the
    # cannot-linked 1 and 4 together: whether Layer 4 refuses it in the clustering or demotes it to
    # review, no cluster mixes lesions and only the two same-lesion merges are accepted. (1-2 trails
    # its rival 2-4 by more than the ambiguity margin, so 2-4 is not left ambiguous by it.)
    assert rows[0.4]["merged_same"] == 2 and rows[0.4]["merged"] in (2, 3)
    assert rows[0.4]["accepted"] == 2 and rows[0.4]["gt_mixed_clusters"] == 0
    # The cannot-link pair stays rejected whatever the threshold.
    assert all(r["rejected"] >= 1 for r in sec["sweep"])
    assert sec["cannot_links"] == 1 and sec["same_pairs"] == 2
    assert sec["best_pure"]["recall"] == 1.0 and sec["best_pure"]["threshold"] <= 0.45
    for r in sec["sweep"]:
        assert r["merged"] + r["queue"] + r["rejected"] == 6
        assert r["purity"] is None or 0.0 <= r["purity"] <= 1.0
    assert "0.50 (adopted)" in markdown_identity(sec)


def test_identity_grid_uses_the_rules_the_run_recorded():
    # One same-lesion pair Layer 1 places mostly apart (node 0.3): under the default node veto (0.5) it
    # is reviewed, under the 0.2 this run recorded it is an auto-merge at 0.5.
    pair = {**_pair(1, 2, 0.8), "components": {"appearance": 0.9, "node": 0.3, "temporal": 0.5}}
    doc = {"pairs": [pair], "lesions": [{"lesion_id": 1, "tracks": [1, 2]}]}
    rows = {}
    for node_merge_min in (0.5, 0.2):
        doc["params"] = {"merge_threshold": 0.5, "reject_threshold": 0.35, "node_merge_min": node_merge_min,
                         "a_constant_from_a_later_version": 1}
        sec = identity_section(doc, {1: "A", 2: "A"}, EvaluationParams())
        rows[node_merge_min] = {r["threshold"]: r for r in sec["table"]}[0.5]
    assert rows[0.5]["merged"] == 0 and rows[0.5]["queue"] == 1
    assert rows[0.2]["merged"] == 1 and rows[0.2]["recall"] == 1.0


def test_quality_counts_flags_and_local3d_feasibility():
    tracks = {"tracks": [_track(1, range(3), (0, 0, 5, 5)), _track(2, range(3), (0, 0, 5, 5), ["blur", "drift"]),
                         _track(3, range(3), (0, 0, 5, 5), ["drift"])]}
    local3d = {"clouds": [{"track_id": 1, "feasible": False}, {"track_id": 3, "feasible": True}]}
    sec = quality_section(tracks, local3d)
    assert sec["clean"] == 0 and sec["flagged"] == 3
    assert sec["counts"] == {"blur": 1, "washing": 0, "drift": 2, "local3d": 1}
    assert "| 3 | 0 | 3 | 1 | 0 | 2 | 1 |" in markdown_quality(sec)


def test_missing_run_directory_is_a_clean_error(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "nope"), "--gt", str(tmp_path)]) == 2
    assert "not a run directory" in capsys.readouterr().err


# ---- end to end: a tiny procedure through `lesionmap analyze`, then `lesionmap evaluate` -----------------

def build_run_dir(tmp: Path) -> tuple[Path, Path]:
    """A tiny synthetic procedure through `lesionmap analyze` with its own VOC boxes as prompts."""
    from app.synth import SynthConfig, generate

    gt_dir, run = tmp / "gt", tmp / "run"
    # speed="fast": the procedure these sanity bounds were set on (a 160 mm colon; at the realistic
    # speed 300 frames make a 60 mm one, with fewer nodes and appearances to grade).
    truth = generate(SynthConfig(frames=300, width=160, height=140, lesions=3, seed=7, speed="fast"), gt_dir)
    config = tmp / "config.json"
    config.write_text(json.dumps({"local3d_max_frames": 8}))
    assert main(["analyze", str(truth.video_path), "--out", str(run), "--voc", str(truth.voc_dir),
                 "--config", str(config)]) == 0
    return run, gt_dir


@pytest.mark.slow
def test_evaluate_writes_every_table_and_figure_with_sane_numbers(tmp_path, capsys):
    run, gt_dir = build_run_dir(tmp_path)
    out = tmp_path / "eval"
    assert main(["evaluate", str(run), "--gt", str(gt_dir), "--out", str(out),
                 "--depth-frames", "6", "--depth-tracks", "2"]) == 0
    assert "wrote" in capsys.readouterr().out
    for name in TABLES:
        assert (out / "tables" / f"{name}.json").is_file() and (out / "tables" / f"{name}.md").is_file()
    for name in FIGURES:
        png = out / "figures" / f"{name}.png"
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "evaluation.json").read_text()
    assert "NaN" not in text  # strict JSON
    rep = json.loads(text)
    assert set(rep["figures"]) == set(FIGURES)
    s = rep["sections"]

    rows = {r["method"]: r for r in s["revisit"]["rows"]}
    assert rows["mapping only"]["events"] == 0 and rows["mapping only"]["distinct_revisit_nodes"] == 0
    assert {"entry_tp050", "entry_tp033", "full_tp050", "full_tp033"} <= set(rows)
    for r in s["revisit"]["localization"]:
        assert r["tolerance"] == 25.0
        for k in ("precision", "recall"):
            assert r[k] is None or 0.0 <= r[k] <= 1.0
    assert [r["tolerance"] for r in s["revisit"]["tolerance_sweep"]] == [10.0, 25.0, 50.0, 100.0]
    assert s["revisit"]["tolerance_sweep"][1] == next(r for r in s["revisit"]["localization"]
                                                      if r["variant"] == "entry_tp050")
    assert s["revisit"]["nodes"] >= 2  # a map to localize against, or the table says nothing
    for name in ("entry_tp050", "full_tp050"):
        assert 0.0 <= rows[name]["localized_fraction"] <= 1.0

    t = s["tracking"]
    assert t["tracks"] >= 1 and t["tracked_frames"] >= 1
    assert 0.0 <= t["mean_iou"] <= 1.0 and 0.0 <= t["outside_gt_fraction"] <= 1.0
    assert all(0.0 <= c <= 1.0 for cov in t["coverage"].values() for c in cov)
    # Every track holds its prompt frame, whose box is the GT box it was seeded from (VOC), so every track
    # is attributed to a lesion, and to the one under its prompt box unless it moved onto another.
    assert t["unattributed_tracks"] == 0 and t["mean_iou"] > 0
    assert all(p["seeded_appearance_coverage"] is not None for p in t["per_track"]
               if p["lesion"] == p["prompt_lesion"])

    ident = s["identity"]
    assert [r["threshold"] for r in ident["table"]] == [0.75, 0.5, 0.45, 0.4]
    for r in ident["table"] + ident["sweep"]:
        assert r["merged"] + r["queue"] + r["rejected"] == ident["pairs"]
        assert r["purity"] is None or 0.0 <= r["purity"] <= 1.0
        assert 0.0 <= r["recall"] <= 1.0
    assert ident["same_pairs"] + ident["different_pairs"] == ident["pairs"]

    d = s["depth"]
    assert set(d["methods"]) == {"classical", "photometric_only", "constant"}
    for body in d["methods"].values():
        o = body["overall"]
        assert o["absrel"] >= 0 and o["rmse_mm"] >= 0 and 0.0 <= o["delta125"] <= 1.0
        assert o["videos"] == len(d["videos"]) >= 1
    assert sorted((out / "depth").glob("track_*/depth/*_pred.npy"))

    q = s["quality"]
    assert q["clean"] + q["flagged"] == q["tracks"] == t["tracks"]
    assert q["local3d_clouds"] >= 1 and all(v >= 0 for v in q["counts"].values())
    md = (out / "evaluation.md").read_text()
    for heading in ("Revisit detection", "Localization against GT", "Tracking", "Lesion identity",
                    "Local 3D depth", "Track quality flags"):
        assert heading in md
    assert not any(math.isnan(x) for x in [t["mean_iou"]])


def test_a_run_of_another_video_is_refused(tmp_path, capsys):
    from app.synth import SynthConfig, generate

    generate(SynthConfig(frames=12, width=64, height=64, lesions=1, seed=2), tmp_path / "gt")
    run = tmp_path / "run"
    run.mkdir()
    (run / "ingest.json").write_text(json.dumps({"video_sha256": "0" * 64}))
    assert main(["evaluate", str(run), "--gt", str(tmp_path / "gt")]) == 2
    assert "another video" in capsys.readouterr().err
