"""The camera's speed: by default it withdraws at the speed of real video (under 1 mm per
frame, about 0.2), and speed="fast" keeps the path of before, several times faster, for quick tests."""

import json
from dataclasses import replace

import numpy as np
import pytest

from app.cli import main
from app.synth import SynthConfig, generate
from app.synth.anatomy import build_colon
from app.synth.config import REALISTIC_MM_PER_FRAME
from app.synth.path import build_path, withdrawal_steps


def _path(cfg: SynthConfig):
    colon = build_colon(cfg)
    return colon, build_path(cfg, colon)


@pytest.mark.parametrize("seed", [7, 11, 101])
def test_the_default_camera_withdraws_at_the_speed_of_real_video(seed):
    cfg = SynthConfig(frames=1200, width=64, height=64, seed=seed)
    assert cfg.speed == "realistic" and cfg.withdrawal_mm_per_frame == REALISTIC_MM_PER_FRAME == 0.2
    colon, path = _path(cfg)
    steps = withdrawal_steps(path.s)
    assert len(steps) == cfg.frames - 1 - path.insertion_end
    # The colon is sized so the mean is the knob's value, to a few per cent on every seed.
    assert steps.mean() == pytest.approx(0.2, rel=0.06)
    assert np.percentile(steps, 95) < 0.6 and steps.max() < 2.0   # fast bursts reach 6-8 times the mean
    # 1,200 frames at that speed cover about 130 mm of colon (the fast preset: 554 mm).
    assert 90 < colon.length < 180 and colon.length == cfg.length_mm
    # The insertion still reaches the cecum and the withdrawal comes back to the start.
    assert path.s.max() > colon.length - 40 and path.s[-1] < 10


def test_the_speed_is_a_per_frame_knob():
    slow = SynthConfig(frames=1500, seed=3, withdrawal_mm_per_frame=0.15)
    quick = replace(slow, withdrawal_mm_per_frame=0.3)
    for cfg in (slow, quick):
        assert withdrawal_steps(_path(cfg)[1].s).mean() == pytest.approx(cfg.withdrawal_mm_per_frame, rel=0.06)
    assert quick.length_mm > 1.6 * slow.length_mm
    # A clip too short for the shortest colon (60 mm) moves faster than asked; a very long one is
    # bounded by the whole colon (1.5 m) and moves slower.
    short = SynthConfig(frames=100, seed=3)
    assert short.length_mm == 60.0 and withdrawal_steps(_path(short)[1].s).mean() > 0.2
    long = SynthConfig(frames=40000, seed=3)
    assert long.length_mm == 1500.0 and withdrawal_steps(_path(long)[1].s).mean() < 0.2


def test_the_fast_preset_renders_the_path_of_before():
    """Figures taken from the generator before the realistic camera speed (SynthConfig(frames=200, seed=7) then)."""
    cfg = SynthConfig(frames=200, seed=7, speed="fast")
    assert cfg.withdrawal_mm_per_frame is None and cfg.length_mm == 160.0
    colon, path = _path(cfg)
    assert colon.length == 160.0 and path.insertion_end == 79
    assert path.s[::40] == pytest.approx([4.8, 68.871136, 135.231711, 106.026236, 54.704972], abs=1e-5)
    assert path.s.sum() == pytest.approx(14635.124858, abs=1e-4)
    assert path.poses[100, :3, 3] == pytest.approx([47.289049, 16.644606, 95.207227], abs=1e-5)
    assert {p: int((path.phase == p).sum()) for p in ("insertion", "withdrawal", "repass")} == {
        "insertion": 80, "withdrawal": 109, "repass": 11}
    assert int(path.fast.sum()) == 1
    big = SynthConfig(frames=1200, seed=101, lesions=5, speed="fast")
    colon, path = _path(big)
    assert colon.length == 554.0 and path.insertion_end == 479
    assert path.s.sum() == pytest.approx(313760.85996, abs=1e-3)
    # ... which withdraws several times faster than real video.
    assert withdrawal_steps(path.s).mean() == pytest.approx(0.8563, abs=1e-3)


def test_speed_settings_are_checked():
    with pytest.raises(ValueError, match="speed"):
        SynthConfig(speed="slow")
    with pytest.raises(ValueError, match="positive"):
        SynthConfig(withdrawal_mm_per_frame=0.0)
    # Switching presets with replace: the realistic value has no meaning under "fast", and back.
    fast = replace(SynthConfig(withdrawal_mm_per_frame=0.3), speed="fast")
    assert fast.withdrawal_mm_per_frame is None
    assert replace(fast, speed="realistic").withdrawal_mm_per_frame == REALISTIC_MM_PER_FRAME


def test_manifests_record_the_speed_and_read_back(tmp_path):
    cfg = SynthConfig(frames=40, width=64, height=48, lesions=1, seed=4, withdrawal_mm_per_frame=3.0)
    truth = generate(cfg, tmp_path / "p")
    m = json.loads((tmp_path / "p" / "manifest.json").read_text())
    assert m["config"]["speed"] == "realistic" and m["config"]["withdrawal_mm_per_frame"] == 3.0
    assert SynthConfig.from_dict(m["config"]) == cfg
    steps = truth.withdrawal_steps()
    assert m["path"]["withdrawal_mm_per_frame"]["mean"] == pytest.approx(steps.mean(), abs=1e-4)
    assert m["path"]["withdrawal_mm_per_frame"]["p95"] == pytest.approx(np.percentile(steps, 95), abs=1e-4)
    assert steps.mean() == pytest.approx(3.0, rel=0.1)
    fast = replace(cfg, speed="fast")
    assert SynthConfig.from_dict(json.loads(json.dumps(fast.to_dict()))) == fast


def test_a_manifest_from_before_the_speed_setting_reads_as_the_fast_preset():
    # The "config" a manifest written before the realistic camera speed holds: the old sizing knob, no speed.
    old = {"frames": 200, "width": 256, "height": 256, "lesions": 3, "seed": 7, "fps": 25.0, "video_id": None,
           "colon_length_mm": None, "mm_per_frame": 0.6, "fov_deg": 110.0, "far_mm": 160.0, "ring_spacing_mm": 1.0,
           "ring_sectors": None, "texel_mm": 0.25, "insertion_share": 0.4, "lateral_wander": 0.25,
           "view_wander_deg": 14.0, "blur_share": 0.06, "fluid_share": 0.03, "bubbles_share": 0.04,
           "min_box_pixels": 12, "place_bin_mm": 10.0, "observation_gap_frames": 3, "depth_scale": 100.0,
           "crf": 18, "workers": 1, "length_mm": 160.0, "sectors": 64, "name": "synth7"}
    cfg = SynthConfig.from_dict(old)
    assert cfg == SynthConfig(frames=200, seed=7, speed="fast") and cfg.length_mm == 160.0
    # An old manifest with another sizing value keeps the length it was rendered at.
    odd = SynthConfig.from_dict({**old, "mm_per_frame": 1.2, "length_mm": 185.0})
    assert odd.speed == "fast" and odd.length_mm == 185.0


def test_cli_speed_flags(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["synth", str(out), "--frames", "40", "--size", "64x48", "--lesions", "1", "--seed", "4",
                 "--mm-per-frame", "3"]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["config"]["speed"] == "realistic" and m["config"]["withdrawal_mm_per_frame"] == 3.0
    assert m["path"]["withdrawal_mm_per_frame"]["mean"] == pytest.approx(3.0, rel=0.1)
    assert "withdrawal" in capsys.readouterr().out
    out = tmp_path / "f"
    assert main(["synth", str(out), "--frames", "16", "--size", "64x48", "--lesions", "1", "--seed", "4",
                 "--speed", "fast"]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["config"]["speed"] == "fast" and m["config"]["withdrawal_mm_per_frame"] is None
    assert m["colon"]["length_mm"] == 160.0
    with pytest.raises(SystemExit):
        main(["synth", str(tmp_path / "x"), "--speed", "fast", "--mm-per-frame", "0.3"])
    with pytest.raises(SystemExit):
        main(["synth", str(tmp_path / "x"), "--mm-per-frame", "-1"])
