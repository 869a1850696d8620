"""VideoFrames' jumps skip the non-reference frames shown before their target, and still give the
exact frames of the sequential decode, in any order of requests."""

from __future__ import annotations

import numpy as np
import pytest

from app.pipeline import video
from app.pipeline.video import VideoFrames, iter_decoded, iter_frames
from tests.utils.videos import encode

GOP = 24


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """IBBBP... with no B-frame used as a reference: three of every four frames between keyframes are
    non-reference ones."""
    rng = np.random.default_rng(1)
    base = rng.integers(0, 200, (64, 96, 3), dtype=np.uint8)

    def image(i):
        rgb = np.roll(base, i, axis=1)
        rgb[:, (i * 3) % 96] = 255
        return rgb

    options = {"g": str(GOP), "keyint_min": str(GOP), "bf": "3", "x264-params": "b-adapt=0:b-pyramid=none:scenecut=0"}
    return encode(tmp_path_factory.mktemp("seek") / "v.mp4", map(image, range(4 * GOP)), options=options)


@pytest.fixture
def decoded_pts(monkeypatch) -> list[int]:
    """The pts of every frame the decoder hands on from now on."""
    seen: list[int] = []
    decoded = video._decoded

    def counted(*args):
        for at, frame in decoded(*args):
            seen.append(frame.pts)
            yield at, frame

    monkeypatch.setattr(video, "_decoded", counted)
    return seen


def test_every_frame_in_a_shuffled_order_is_the_sequential_frame(clip):
    truth = dict(iter_frames(clip))
    order = list(np.random.default_rng(2).permutation(len(truth))) + [5, 6, 7, 8, 30, 29, 95, 94, 0]
    with VideoFrames(clip) as frames:
        for i in order:
            assert np.array_equal(frames.read(int(i)), truth[int(i)]), f"frame {i}"


def test_a_jump_decodes_the_reference_frames_before_its_target_and_not_the_others(clip, decoded_pts):
    seen = decoded_pts
    with VideoFrames(clip) as frames:
        target = 2 * GOP + GOP - 2  # late in the third GOP
        frames.read(target)
        before = [p for p in seen if frames._index[p] < target]
        # Of the GOP's 22 frames before the target only the keyframe and the P-frames are decoded.
        assert 2 <= len(before) <= GOP // 4 + 1, len(before)
        # A step forward after it still gets every frame, B-frames included.
        truth = dict(iter_frames(clip))
        for i in range(target + 1, target + 6):
            assert np.array_equal(frames.read(i), truth[i]), f"frame {i}"


def test_windows_going_back_are_the_sequential_frames(clip):
    truth = dict(iter_frames(clip))
    with VideoFrames(clip) as frames:
        got = list(frames.backward(80, 10, stride=3, window=5))
    assert [i for i, _ in got] == list(range(80, 10, -3))
    assert all(np.array_equal(rgb, truth[i]) for i, rgb in got)


def test_layer_1s_strided_decode_skips_the_unused_b_frames_and_gives_the_same_frames(clip, decoded_pts):
    every = dict(iter_frames(clip, 2))
    got = list(iter_decoded(clip, stride=2))
    assert [f.index for f in got] == sorted(every)
    assert all(np.array_equal(f.rgb, every[f.index]) for f in got)
    assert len(decoded_pts) < 0.8 * 4 * GOP  # the odd B-frames were not decoded


def test_going_back_decodes_each_frame_about_once(clip, decoded_pts):
    """Windows end at keyframes: one that began between two of them decoded the frames from the
    keyframe up to its start again, for every window. What is left over is the decoder's reordering
    delay: the frames after a window's end it needs before handing on that window's last B-frames."""
    truth = dict(iter_frames(clip))
    with VideoFrames(clip) as frames:
        got = list(frames.backward(4 * GOP - 1, -1))
    assert [i for i, _ in got] == list(range(4 * GOP - 1, -1, -1))
    assert all(np.array_equal(rgb, truth[i]) for i, rgb in got)
    assert len(decoded_pts) < 4 * GOP + GOP // 4, len(decoded_pts)  # fixed windows of 32: 104


def test_going_back_from_past_the_end_starts_at_the_last_frame_on_the_grid(clip):
    with VideoFrames(clip) as frames:
        got = [i for i, _ in frames.backward(4 * GOP + 4, 4 * GOP - 12, stride=3)]
    assert got == list(range(4 * GOP + 4 - 6, 4 * GOP - 12, -3))


def test_going_back_past_the_first_frame_ends_there(clip):
    with VideoFrames(clip) as frames:
        got = [i for i, _ in frames.backward(7, -50, stride=2)]
    assert got == [7, 5, 3, 1]
