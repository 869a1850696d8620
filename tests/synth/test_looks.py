"""Look families: the same procedure (anatomy, path, lesions, truth) under another mucosa, texture or
light, so that Layer 1 can be checked on a look it was not tuned on."""

import hashlib

import numpy as np
import pytest

from app.synth import SynthConfig, render
from app.synth.looks import HELD_OUT_LOOK, LOOKS

CFG = dict(frames=24, width=64, height=64, lesions=2, seed=11)


def test_the_default_look_renders_the_bytes_of_before():
    f = next(render(SynthConfig(**CFG), [9]))
    # frame 9 of this procedure as app.synth rendered it before looks existed (main at 298c7c3)
    assert hashlib.sha256(f.rgb.tobytes()).hexdigest() == \
        "156cc2451f017d41e50f324c01caa6ed242e8d9ade75518c9494b11c3431b5c7"


@pytest.mark.parametrize("name", sorted(set(LOOKS) - {"default"}))
def test_a_look_changes_the_picture_and_nothing_else(name):
    base = next(render(SynthConfig(**CFG), [9]))
    other = next(render(SynthConfig(look=name, **CFG), [9]))
    assert other.depth.tobytes() == base.depth.tobytes() and other.pose.tobytes() == base.pose.tobytes()
    assert other.arc_length == base.arc_length and [b[0] for b in other.boxes] == [b[0] for b in base.boxes]
    lit = base.depth > 0
    assert np.abs(other.rgb[lit].astype(int) - base.rgb[lit].astype(int)).mean() > 3.0


def test_the_held_out_family_is_one_of_them_and_unknown_looks_are_refused():
    assert HELD_OUT_LOOK in LOOKS and HELD_OUT_LOOK != "default"
    with pytest.raises(ValueError, match="look must be one of default, coarse, glossy, pale"):
        SynthConfig(look="neon")
