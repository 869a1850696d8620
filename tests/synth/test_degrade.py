"""Degraded frames change the picture only; the geometry's truth stays."""

import numpy as np
import pytest

from app.synth import SynthConfig
from app.synth.degrade import degrade
from app.synth.renderer import build_world, render_pose, tone

CFG = SynthConfig(frames=40, width=96, height=96, lesions=1, seed=2)


@pytest.mark.parametrize("kind", ["blur", "fluid", "bubbles"])
def test_each_degradation_changes_the_image_inside_the_field_of_view(kind):
    world = build_world(CFG)
    clean = tone(world, render_pose(world, world.path.poses[10], float(world.path.s[10]))["rgb"])
    bad = degrade(world, 10, clean, (kind,))
    assert bad.shape == clean.shape and bad.dtype == np.float32
    diff = np.abs(bad - clean).mean(-1)
    assert diff[world.fov_mask].mean() > 0.004
    assert np.array_equal(bad, degrade(world, 10, clean, (kind,)))    # a function of (seed, frame)


def test_degraded_frames_are_recorded_and_keep_their_depth():
    world = build_world(SynthConfig(frames=40, width=96, height=96, lesions=1, seed=2, fluid_share=0.5,
                                    bubbles_share=0.5))
    from app.synth.degrade import degradations_for
    from app.synth.renderer import render_frame

    marked = [i for i in range(CFG.frames) if degradations_for(world, i)]
    assert marked, "with half the frames meant to be degraded, some are"
    i = marked[0]
    fr = render_frame(world, i)
    raw = render_pose(world, world.path.poses[i], float(world.path.s[i]))
    assert fr.degradations == degradations_for(world, i)
    assert np.array_equal(fr.depth, raw["depth"])
