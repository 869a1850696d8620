"""Same seed, same bytes: rendered arrays and every written file."""

import hashlib

import numpy as np

from app.synth import SynthConfig, generate, render
from app.synth.renderer import build_world

CFG = SynthConfig(frames=24, width=64, height=64, lesions=2, seed=11)


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_rendered_arrays_are_byte_identical_for_one_seed():
    a = list(render(CFG, [0, 9, 17]))
    build_world.cache_clear()           # rebuild the world from scratch, not from the cache
    b = list(render(CFG, [0, 9, 17]))
    for x, y in zip(a, b, strict=True):
        assert x.rgb.tobytes() == y.rgb.tobytes()
        assert x.depth.tobytes() == y.depth.tobytes()
        assert x.pose.tobytes() == y.pose.tobytes() and x.boxes == y.boxes


def test_another_seed_renders_another_procedure():
    a = next(render(CFG, [5]))
    b = next(render(SynthConfig(frames=24, width=64, height=64, lesions=2, seed=12), [5]))
    assert not np.array_equal(a.rgb, b.rgb)


def test_written_files_are_byte_identical_for_one_seed(tmp_path):
    generate(CFG, tmp_path / "a")
    build_world.cache_clear()
    generate(CFG, tmp_path / "b")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert any(str(f) == "video.mp4" for f in files) and len(files) > 2 * CFG.frames
    for f in files:
        assert _digest(tmp_path / "a" / f) == _digest(tmp_path / "b" / f), f


def test_a_process_pool_writes_the_same_bytes(tmp_path):
    from dataclasses import replace

    generate(CFG, tmp_path / "one")
    generate(replace(CFG, workers=2), tmp_path / "two")
    for f in ("video.mp4", "boxes.json", "truth.npz", "depth/000013.png", "voc/000013.xml"):
        assert _digest(tmp_path / "one" / f) == _digest(tmp_path / "two" / f), f
