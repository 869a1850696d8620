"""`lesionmap synth OUT --same-colon-as DIR`: a second examination of one colon."""

import json

import numpy as np
import pytest

from app.cli import main
from app.synth import SynthConfig, build_world, generate, load_truth, render_frame
from app.synth.followup import Followup, build_followup_world, generate_followup, world_of

EARLIER = SynthConfig(frames=300, width=96, height=80, lesions=4, seed=7, colon_length_mm=200.0)


def _follow(seed: int, **kw) -> Followup:
    return Followup.from_seed(EARLIER, [les.unique_id for les in build_world(EARLIER).lesions], seed, **kw)


def test_the_anatomy_and_the_kept_lesions_are_the_earlier_ones():
    a = build_world(EARLIER)
    follow = _follow(8, growth_share=1.0, removal_chance=1.0, new_chance=1.0)
    b = build_followup_world(EARLIER, follow)
    assert np.array_equal(a.colon.vertices, b.colon.vertices)
    assert a.colon.length == b.colon.length
    kept = {les.unique_id: les for les in b.lesions}
    assert len(follow.removed) == 1 and follow.removed[0] not in kept
    for les in a.lesions:
        if les.unique_id in follow.removed:
            continue
        other = kept[les.unique_id]
        assert (other.s, other.theta, other.kind, other.colour_name) == (les.s, les.theta, les.kind, les.colour_name)
        assert other.diameter_mm >= les.diameter_mm           # growth_share 1: none shrank
    assert sum(kept[les.unique_id].diameter_mm > les.diameter_mm for les in a.lesions if les.unique_id in kept) >= 2
    new = [les for les in b.lesions if les.unique_id.endswith("_new1")]
    assert len(new) == 1
    assert min(abs(new[0].s - les.s) for les in a.lesions if les.unique_id in kept) >= 20.0
    # the mesh and the object map number lesions by position
    assert [les.index for les in b.lesions] == list(range(1, len(b.lesions) + 1))


def test_the_path_light_and_orientation_are_new():
    a = build_world(EARLIER)
    b = build_followup_world(EARLIER, _follow(8, frames=360))
    assert b.path.s.size == 360 and not np.allclose(a.path.s[:50], b.path.s[:50])
    assert b.shading.gain != a.shading.gain
    # the same lesion-free start of the colon, rendered twice, looks different
    assert np.abs(render_frame(a, 0).rgb.astype(int) - render_frame(b, 0).rgb.astype(int)).mean() > 3


def test_command_writes_the_second_examination_and_its_ground_truth(tmp_path, capsys):
    a_dir, b_dir = tmp_path / "a", tmp_path / "b"
    generate(SynthConfig(frames=40, width=64, height=48, lesions=2, seed=3), a_dir)
    assert main(["synth", str(b_dir), "--same-colon-as", str(a_dir), "--seed", "5", "--frames", "44"]) == 0
    assert "second examination" in capsys.readouterr().out
    truth = load_truth(b_dir)
    m = json.loads((b_dir / "manifest.json").read_text())
    section = m["same_colon_as"]
    assert section["earlier"]["video_id"] == "synth3" and truth.frame_count == 44
    assert set(section["lesions"]["same"]) | set(section["lesions"]["removed"]) == set(load_truth(a_dir).lesion_ids)
    assert m["colon"]["length_mm"] == json.loads((a_dir / "manifest.json").read_text())["colon"]["length_mm"]
    # the world can be rebuilt from the manifest alone (evaluation reads the masks from it)
    assert [les.unique_id for les in world_of(truth).lesions] == truth.lesion_ids


def test_command_refuses_a_chain_and_the_same_seed(tmp_path):
    a_dir, b_dir = tmp_path / "a", tmp_path / "b"
    generate(SynthConfig(frames=20, width=64, height=48, lesions=1, seed=3), a_dir)
    with pytest.raises(ValueError, match="seed other than"):
        generate_followup(a_dir, b_dir, seed=3, frames=20)
    generate_followup(a_dir, b_dir, seed=4, frames=20)
    with pytest.raises(SystemExit, match="render every examination against the first"):
        main(["synth", str(tmp_path / "c"), "--same-colon-as", str(b_dir)])
    with pytest.raises(SystemExit, match="not an app.synth procedure"):
        main(["synth", str(tmp_path / "d"), "--same-colon-as", str(tmp_path / "nothing")])
