from __future__ import annotations

import numpy as np
import pytest

from app.pipeline import video
from app.pipeline.registry import RegistryBuilder, choose_stride
from tests.pipeline.topology.strip_video import make_strip_video


def test_stride_choice_follows_procedure_length():
    assert choose_stride(45000) == 2
    assert choose_stride(400) == 1
    assert choose_stride(6000, long_procedure_frames=10000) == 1


def test_registry_maps_index_frame_and_time(tmp_path):
    truth = make_strip_video(tmp_path, frames=40, size=(128, 112))
    b = RegistryBuilder(stride=3, fps=truth.fps)
    for fr in video.iter_decoded(truth.video_path, stride=3, width=64):
        b.add(fr.index, fr.time_s, (fr.source_width, fr.source_height), fr.rgb.shape)
    reg = b.build()
    assert reg.size == 14                       # frames 0, 3, ..., 39
    assert reg.video_frame(5) == 15
    assert reg.video_frames[-1] == 39
    assert reg.registry_index(16) == 5 and reg.registry_index(10_000) == 13
    assert reg.source_size == (128, 112) and reg.work_size == (64, 56)
    np.testing.assert_allclose(reg.timestamps, np.arange(14) * 3 / truth.fps, atol=1e-6)
    assert reg.work_to_source() == 2.0
    doc = reg.to_json()
    assert doc["stride"] == 3 and doc["size"] == 14


def test_registry_refuses_a_gap_in_the_sequence():
    b = RegistryBuilder(stride=2, fps=25)
    b.add(0, 0.0, (10, 10), (10, 10, 3))
    with pytest.raises(ValueError):
        b.add(4, 0.16, (10, 10), (10, 10, 3))


def test_missing_pts_fall_back_to_the_nominal_rate():
    b = RegistryBuilder(stride=2, fps=25)
    b.add(0, 0.0, (10, 10), (10, 10, 3))
    b.add(2, float("nan"), (10, 10), (10, 10, 3))
    assert b.build().timestamps[1] == pytest.approx(0.08)
