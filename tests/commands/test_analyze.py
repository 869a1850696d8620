"""`lesionmap analyze`: every stage headless into a run directory; the same config gives the same record."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.pipeline.record import validate_record
from tests.utils.videos import blob_box, write_blob_video


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return write_blob_video(tmp_path_factory.mktemp("v") / "twice.mp4", frames=36, hidden=range(14, 22))


def _strip_times(record):
    prov = dict(record["provenance"])
    for key in ("created_at", "started_at", "stage_times"):
        prov.pop(key)
    return {**record, "provenance": prov}


def test_analyze_writes_every_layer_and_is_reproducible(video, tmp_path):
    prompts = tmp_path / "prompts.json"
    prompts.write_text(json.dumps([{"frame": 6, "box": blob_box(6), "label": "polyp"},
                                   {"frame": 28, "box": blob_box(28)}]))
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"identity_merge_threshold": 0.55, "local3d_max_frames": 12}))
    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert main(["analyze", str(video), "--out", str(out), "--prompts", str(prompts),
                     "--config", str(config)]) == 0
        for file in ("config.json", "validation.json", "topology.json", "tracks.json", "local3d.json",
                     "identity.json", "record.json"):
            assert (out / file).is_file(), file
        assert not (out / "proposals.json").exists()  # only with --propose
        runs.append(json.loads((out / "record.json").read_text()))
    record = runs[0]
    assert validate_record(record) == []
    assert _strip_times(runs[0]) == _strip_times(runs[1])
    assert record["provenance"]["config"]["identity_merge_threshold"] == 0.55
    tracks = json.loads((tmp_path / "a" / "tracks.json").read_text())["tracks"]
    assert [t["id"] for t in tracks] == [1, 2] and all(t["frames"] for t in tracks)
    assert tracks[0]["frames"][0].keys() >= {"frame", "box", "score", "outside"}
    identity = json.loads((tmp_path / "a" / "identity.json").read_text())
    assert len(identity["pairs"]) == 1 and identity["pairs"][0].keys() >= {"a", "b", "score", "components",
                                                                           "proposal", "reason"}
    assert identity["params"]["merge_threshold"] == 0.55
    clouds = json.loads((tmp_path / "a" / "local3d.json").read_text())["clouds"]
    assert len(clouds) == 2 and all((tmp_path / "a" / c["ply"]).is_file() for c in clouds)
    image = record["lesions"][0]["tracks"][0]["representative_image"]
    assert (tmp_path / "a" / image).is_file()
    validation = json.loads((tmp_path / "a" / "validation.json").read_text())
    assert validation["valid"] and validation["counts"]["tracks"] == 2


def test_analyze_without_prompts_still_maps(video, tmp_path):
    assert main(["analyze", str(video), "--out", str(tmp_path / "r")]) == 0
    record = json.loads((tmp_path / "r" / "record.json").read_text())
    assert record["lesions"] == [] and record["topology"]["variant_table"]


def test_analyze_refuses_bad_input(video, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"frame": 6, "box": [5, 5, 1, 1]}]))
    assert main(["analyze", str(video), "--out", str(tmp_path / "x"), "--prompts", str(bad)]) == 2
    assert "nothing imported" in capsys.readouterr().err
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"tracker_engine": "nope"}))
    assert main(["analyze", str(video), "--out", str(tmp_path / "y"), "--config", str(config)]) == 2
    assert "LESIONMAP_TRACKER_ENGINE='nope' is unknown" in capsys.readouterr().err
    assert main(["analyze", str(tmp_path / "missing.mp4"), "--out", str(tmp_path / "z")]) == 2


def test_analyze_propose_writes_proposals_that_no_label_changes(video, tmp_path):
    """`--propose`: the blob boxed once, at frame 6, is proposed where it shows again (frames 22-35); a
    prompt's label (where an import would carry a lesion id) changes nothing the search finds."""
    runs = []
    for name, label in (("plain", None), ("labelled", "synth7_3")):
        prompts = tmp_path / f"{name}.json"
        prompts.write_text(json.dumps([{"frame": 6, "box": blob_box(6), "label": label}]))
        out = tmp_path / name
        assert main(["analyze", str(video), "--out", str(out), "--prompts", str(prompts), "--propose"]) == 0
        runs.append(json.loads((out / "proposals.json").read_text()))
    assert runs[0] == runs[1]
    best = runs[0]["proposals"][0]
    assert best["rank"] == 1 and best["status"] == "pending" and 22 <= best["frame"] <= 35
    assert runs[0]["engine"]["name"] == "nanotrack-backbone" and runs[0]["params"]["max_proposals"] == 5
