"""Layer 3's inputs from a video: the chosen frames at the depth engine's working width, masks and
camera at that size, so that no frame is decoded and converted at source size only to be shrunk."""

from __future__ import annotations

import numpy as np
import pytest

from app.engines.depth.classical import ClassicalDepth
from app.pipeline.assemble import FrameBox, local3d_inputs
from app.pipeline.local3d import default_intrinsics
from app.pipeline.tracking.masks import rle_encode
from app.pipeline.video import VideoFrames
from tests.utils.videos import write_panning_video

SIZE = (640, 480)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    return write_panning_video(tmp_path_factory.mktemp("l3") / "v.mp4", frames=40, size=SIZE)


def _track(mask_size=(160, 120)) -> list[FrameBox]:
    mask = np.zeros(mask_size[::-1], bool)
    mask[40:80, 60:100] = True
    return [FrameBox(frame=i, box=(240.0, 160.0, 400.0, 320.0), outside=i in (5, 6), mask_rle=rle_encode(mask))
            for i in range(2, 30)]


def test_frames_come_at_the_engines_working_width_with_the_camera_scaled(clip):
    engine = ClassicalDepth()
    got = local3d_inputs(clip, _track(), representative=12, cap=8, width=engine.work_width)
    assert engine.work_width == 320
    assert all(f.shape == (240, 320, 3) for f in got.frames)
    assert all(m.shape == (240, 320) and m[110, 160] and not m[10, 10] for m in got.masks)
    K = default_intrinsics(*SIZE)
    assert got.intrinsics[0, 0] == pytest.approx(K[0, 0] / 2)
    assert got.intrinsics[:2, 2] == pytest.approx([159.5, 119.5])
    assert got.indices[got.rep] == 12 and 5 not in got.indices and len(got.indices) == 8
    with VideoFrames(clip, 320, "AREA") as video:  # shrunk by area averaging, as the engine shrank them
        assert all(np.array_equal(f, video.read(i)) for f, i in zip(got.frames, got.indices, strict=True))
    with VideoFrames(clip, 320) as video:  # not the scaler's bilinear default
        assert not np.array_equal(got.frames[0], video.read(got.indices[0]))


def test_without_a_working_width_frames_stay_at_source_size(clip):
    got = local3d_inputs(clip, _track(), representative=12, cap=8)
    assert got.frames[0].shape == (480, 640, 3) and got.masks[0].shape == (480, 640)
    assert got.intrinsics == pytest.approx(default_intrinsics(*SIZE))
