"""Re-propagation from keyframes: only the stretches beside a changed keyframe are tracked again, from
both ends, and every frame says where its box came from."""

from __future__ import annotations

import pytest

from app.pipeline.tracking import track_prompt
from app.pipeline.tracking.correct import (
    Keyframe,
    end_track,
    join_frames,
    repropagate,
    split_track,
    stretches,
)
from app.pipeline.tracking.prompts import Prompt
from app.pipeline.video import VideoFrames
from tests.pipeline.tracking.test_track import Scripted, _video

PROMPT = Prompt(frame=10, box=(100.0, 60.0, 160.0, 120.0), source="json")


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return _video(tmp_path_factory.mktemp("v") / "v.mp4")


@pytest.fixture(scope="module")
def track(video):
    return track_prompt(video, PROMPT, Scripted(), stride=1)


def _boxes(track):
    return {f.frame: tuple(round(v, 2) for v in f.box) for f in track.frames}


def test_stretches_of_a_change():
    assert stretches([10, 40], [25]) == [(10, 40)]
    assert stretches([10, 25, 40], [25]) == [(10, 25), (25, 40)]
    assert stretches([10, 40], [50]) == [(40, None)]
    assert stretches([10], [10]) == [(None, 10), (10, None)]


def test_a_keyframe_changes_the_frames_between_its_neighbours_and_no_others(video, track):
    at40 = next(f for f in track.frames if f.frame == 40).box
    moved = (160.0, 60.0, 220.0, 120.0)  # 30 source px right of where the tracker had frame 25
    keys = [Keyframe(10, PROMPT.box, "prompt"), Keyframe(25, moved), Keyframe(40, at40)]
    with VideoFrames(video, 160) as source:
        out = repropagate(source, Scripted(lost_at={32}), track, keys, changed=[25])
    before, after = _boxes(track), _boxes(out)
    assert sorted(after) == sorted(before)
    assert all(after[i] == before[i] for i in before if i <= 10 or i >= 40)
    assert all(after[i] != before[i] for i in range(11, 33))
    # past the loss at 32 only the backward run from 40 (the box the tracker had) sees the lesion
    assert all(after[i] == pytest.approx(before[i], abs=0.01) for i in range(33, 40))
    origin = {f.frame: f.origin for f in out.frames}
    assert origin[10] == "prompt" and origin[25] == "keyframe" and origin[40] == "keyframe"
    assert after[25] == moved
    # Forward from 25 and backward from 40 both lose the lesion at 32: the box there is interpolated
    # between the keyframes the physician vouched for; next to a keyframe its own run's box dominates.
    assert origin[32] == "interpolated"
    assert after[32][0] == pytest.approx(moved[0] + (at40[0] - moved[0]) * 7 / 15, abs=0.01)
    assert {origin[i] for i in range(11, 40) if i not in (25, 32)} == {"propagated"}
    assert after[26][0] == pytest.approx(moved[0] + 2, abs=0.7)  # one working px a frame from 25
    # the frames between the prompt and 25 blend forward from the prompt with backward from 25
    w = (20 - 10) / 15
    assert after[20][0] == pytest.approx((1 - w) * (100 + 20) + w * (moved[0] - 10), abs=1.0)
    assert all(not f.outside for f in out.frames)
    assert (out.first, out.last) == (track.first, track.last)


def test_a_keyframe_after_the_last_propagates_on_until_lost(video, track):
    keys = [Keyframe(10, PROMPT.box, "prompt"), Keyframe(30, (0.0, 0.0, 60.0, 60.0))]
    with VideoFrames(video, 160) as source:
        out = repropagate(source, Scripted(lost_at={45}), track, keys, changed=[30])
    after = _boxes(out)
    assert max(after) == 45 and next(f for f in out.frames if f.frame == 45).outside
    assert out.last == 44 and out.ended["forward"] == "scripted"
    assert after[31] == pytest.approx((2.0, 0.0, 62.0, 60.0), abs=0.7)


def test_end_split_join(track):
    ended = end_track(track, 30, "forward")
    assert ended.last == 30 and max(f.frame for f in ended.frames) == 30 and ended.ended["forward"] == "physician"
    a, b = split_track(track, 30)
    assert (a.first, a.last, b.first, b.last) == (track.first, 29, 30, track.last)
    assert [f.frame for f in join_frames(a, b)] == [f.frame for f in track.frames]
    with pytest.raises(ValueError, match="overlap"):
        join_frames(track, b)


class Unsure(Scripted):
    """Scripted, but unsure of itself going backward (a run that drifted off the lesion)."""

    def propagate_iter(self, frames, prompt_box, direction):
        for result in super().propagate_iter(frames, prompt_box, direction):
            if direction == "backward":
                result.score = 0.1
            yield result


def test_where_the_runs_meet_the_surer_one_counts_more(video, track):
    moved = (100.0 + 2 * 30 + 40, 60.0, 160.0 + 2 * 30 + 40, 120.0)  # frame 40, 40 px right of the tracker
    keys = [Keyframe(10, PROMPT.box, "prompt"), Keyframe(40, moved)]
    with VideoFrames(video, 160) as source:
        sure = repropagate(source, Scripted(), track, keys, changed=[40])
        unsure = repropagate(source, Unsure(), track, keys, changed=[40])
    forward_x = 100 + 2 * 15  # frame 25, halfway: the forward run's box
    assert _boxes(sure)[25][0] == pytest.approx(forward_x + 20, abs=1.0)  # equal scores: halfway between
    assert _boxes(unsure)[25][0] == pytest.approx(forward_x + 40 * 0.1 / 1.0, abs=1.0)
