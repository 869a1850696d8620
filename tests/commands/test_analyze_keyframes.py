"""`lesionmap analyze --keyframes FILE`: a physician's keyframes applied headless, through the same
correction stage the server's queue runs, then Layers 3 and 4 again; the record says so."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.pipeline.record import validate_record
from tests.utils.videos import blob_box, write_blob_video


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return write_blob_video(tmp_path_factory.mktemp("v") / "blob.mp4", frames=30)


def test_keyframes_correct_the_track_headless(video, tmp_path):
    prompts = tmp_path / "prompts.json"
    prompts.write_text(json.dumps([{"frame": 6, "box": blob_box(6)}]))
    moved = [v + 5 for v in blob_box(20)]
    keys = tmp_path / "keyframes.json"
    keys.write_text(json.dumps([{"track": 1, "frame": 20, "box": moved}]))
    plain, fixed = tmp_path / "plain", tmp_path / "fixed"
    assert main(["analyze", str(video), "--out", str(plain), "--prompts", str(prompts)]) == 0
    assert main(["analyze", str(video), "--out", str(fixed), "--prompts", str(prompts), "--keyframes", str(keys)]) == 0
    before = json.loads((plain / "record.json").read_text())
    after = json.loads((fixed / "record.json").read_text())
    assert validate_record(after) == []
    entry = after["lesions"][0]["tracks"][0]
    assert entry["track_id"] == 1 and [(k["frame"], k["kind"]) for k in entry["keyframes"]] == [(20, "drawn")]
    origins = [(o["first"], o["last"], o["origin"]) for o in entry["frame_origins"]]
    assert (20, 20, "keyframe") in origins and (6, 6, "prompt") in origins
    assert before["lesions"][0]["tracks"][0]["keyframes"] == []
    frames = {f["frame"]: f for f in json.loads((fixed / "tracks.json").read_text())["tracks"][0]["frames"]}
    assert frames[20]["box"] == pytest.approx(moved, abs=0.01) and frames[20]["origin"] == "keyframe"
    assert "tracking.correct" in after["provenance"]["stage_times"]


def test_a_keyframe_the_track_cannot_take_is_refused(video, tmp_path, capsys):
    prompts = tmp_path / "prompts.json"
    prompts.write_text(json.dumps([{"frame": 6, "box": blob_box(6)}]))
    keys = tmp_path / "keyframes.json"
    keys.write_text(json.dumps([{"track": 1, "frame": 500, "box": blob_box(6)}]))
    assert main(["analyze", str(video), "--out", str(tmp_path / "r"), "--prompts", str(prompts),
                 "--keyframes", str(keys)]) == 2
    assert "outside the video" in capsys.readouterr().err
    keys.write_text(json.dumps([{"track": 1, "frame": 5, "box": [100, 10, 400, 50]}]))
    assert main(["analyze", str(video), "--out", str(tmp_path / "t"), "--prompts", str(prompts),
                 "--keyframes", str(keys)]) == 2
    assert "past the frame width" in capsys.readouterr().err
    keys.write_text(json.dumps([{"track": 1, "frame": 5}]))
    assert main(["analyze", str(video), "--out", str(tmp_path / "s"), "--prompts", str(prompts),
                 "--keyframes", str(keys)]) == 2
