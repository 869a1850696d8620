"""track_prompt plumbing with a scripted tracker that reads the frame number off the pixels: which
frames are decoded, in what order, at which size, and how ends and boxes come out."""

from __future__ import annotations

import av
import numpy as np
import pytest

from app.engines.tracker.common import StreamingTracker
from app.pipeline.tracking import TrackingCancelled, track_prompt
from app.pipeline.tracking.masks import rle_decode
from app.pipeline.tracking.prompts import Prompt
from app.pipeline.video import VideoFrames, read_frames
from app.values import MaskletFrame

BITS = 8  # the frame number is written as 8 black/white vertical stripes


def _video(path, n=60, size=(320, 240), gop=8):
    w, h = size
    c = av.open(str(path), "w")
    s = c.add_stream("libx264", rate=25)
    s.width, s.height, s.pix_fmt = w, h, "yuv420p"
    s.options = {"g": str(gop), "bf": "2", "crf": "10"}
    for i in range(n):
        img = np.zeros((h, w, 3), np.uint8)
        for b in range(BITS):
            if i >> b & 1:
                img[:, b * w // BITS:(b + 1) * w // BITS] = 255
        for p in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()
    return path


def _index(rgb):
    w = rgb.shape[1]
    centres = [int((b + 0.5) * w / BITS) for b in range(BITS)]
    return sum(1 << b for b, x in enumerate(centres) if rgb[:, x].mean() > 128)


class Scripted(StreamingTracker):
    """Box = prompt box shifted by one working pixel per frame from the prompt; lost at `lost_at`."""

    name = "scripted"

    def __init__(self, lost_at=(), work_width=160, missing_at=()):
        self.lost_at = set(lost_at)
        self.missing_at = set(missing_at)
        self.work_width = work_width
        self.seen: list[tuple[str, int, tuple]] = []

    def propagate_iter(self, frames, prompt_box, direction):
        start = None
        for rgb in frames:
            i = _index(rgb)
            start = i if start is None else start
            self.seen.append((direction, i, rgb.shape))
            d = i - start
            box = (prompt_box[0] + d, prompt_box[1], prompt_box[2] + d, prompt_box[3])
            mask = np.zeros(rgb.shape[:2], bool)
            mask[int(box[1]):int(box[3]), max(0, int(box[0])):int(box[2])] = True
            if i in self.lost_at:
                yield MaskletFrame(box, None, 0.0, lost=True, reason="scripted")
                return
            if i in self.missing_at:
                yield MaskletFrame(box, None, 0.0, reason="scripted", missing=True)
                continue
            yield MaskletFrame(box, mask, 0.9)


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return _video(tmp_path_factory.mktemp("v") / "v.mp4")


def test_seeking_windows_match_sequential_decode(video):
    want = read_frames(video, range(5, 40, 3), width=160)
    with VideoFrames(video, 160) as frames:
        assert frames.seekable and frames.frame_count == 60 and frames.source_size == (320, 240)
        got = dict(frames.frames(5, 40, 3))
        back = [i for i, _ in frames.backward(40, 3, 3, window=4)]
    assert sorted(got) == sorted(want)
    assert all(np.array_equal(got[i], want[i]) for i in want)
    assert back == list(range(40, 3, -3))


def test_picked_frames_match_sequential_decode_across_keyframes(video):
    asked = [41, 3, 4, 17, 17, 30, 59, 58, 9]  # unsorted, repeated, within and across GOPs of 8
    want = read_frames(video, asked, width=160)
    with VideoFrames(video, 160) as frames:
        got = list(frames.pick([*asked, 60, -1]))  # the two outside the video are left out
    assert [i for i, _ in got] == sorted(set(asked))
    assert all(np.array_equal(rgb, want[i]) for i, rgb in got)


def test_track_goes_both_ways_until_lost_on_the_stride_grid(video):
    tracker = Scripted(lost_at={14, 38})
    prompt = Prompt(frame=26, box=(100.0, 60.0, 160.0, 120.0), source="json")
    track = track_prompt(video, prompt, tracker, stride=2)
    got = [f.frame for f in track.frames]
    assert got == list(range(14, 39, 2))
    assert [f.frame for f in track.frames if f.outside] == [14, 38]
    assert (track.first, track.last) == (16, 36)
    assert track.ended == {"forward": "scripted", "backward": "scripted"}
    # frames reached the tracker at working width, forward from the prompt, then backward from it
    assert all(shape == (120, 160, 3) for _, _, shape in tracker.seen)
    assert [i for d, i, _ in tracker.seen if d == "backward"] == list(range(26, 13, -2))
    # boxes come back in source pixels: one working pixel = two source pixels
    by_frame = {f.frame: f for f in track.frames}
    assert by_frame[26].box == pytest.approx((100, 60, 160, 120), abs=0.6)
    assert by_frame[30].box[0] == pytest.approx(100 + 2 * 4, abs=0.6)
    assert rle_decode(by_frame[30].mask_rle).shape == (120, 160)
    assert by_frame[38].mask_rle is None
    assert track.representative in range(16, 37, 2)
    assert track.quality["local3d"] is None and "params" in track.quality


def test_max_frames_and_video_bounds(video):
    track = track_prompt(video, Prompt(frame=4, box=(10, 10, 50, 50)), Scripted(), stride=1, max_frames=10)
    assert [f.frame for f in track.frames] == list(range(0, 14))
    assert track.ended == {"forward": "max_frames", "backward": "video_bounds"}
    assert not any(f.outside for f in track.frames)


def test_progress_and_cancel(video):
    calls = []
    track_prompt(video, Prompt(frame=10, box=(10, 10, 50, 50)), Scripted(lost_at={20, 5}), stride=1,
                 progress=lambda done, bound: calls.append((done, bound)))
    assert calls[-1][0] == len(range(5, 21)) and calls[0][1] >= calls[-1][0]
    with pytest.raises(TrackingCancelled):
        track_prompt(video, Prompt(frame=10, box=(10, 10, 50, 50)), Scripted(), stride=1,
                     cancelled=lambda: len(calls) > 0)


def test_json_shape(video):
    track = track_prompt(video, Prompt(frame=20, box=(10, 10, 50, 50), label="polyp"), Scripted(lost_at={24, 18}))
    doc = track.to_json("t1")
    assert doc["id"] == "t1" and doc["prompt"]["frame"] == 20 and doc["prompt"]["label"] == "polyp"
    assert {"frames", "first", "representative", "last", "quality", "engine"} <= set(doc)
    assert doc["frames"][0] == {"frame": 18, "box": doc["frames"][0]["box"], "score": 0.0, "outside": True}
    assert set(doc["frames"][1]) == {"frame", "box", "score", "outside"}
    masks = track.masks_json()
    assert masks["size"] == [120, 160] and set(masks["frames"]) == {"19", "20", "21", "22", "23"}


def test_prompt_outside_the_video_is_refused(video):
    with pytest.raises(ValueError, match="outside the video"):
        track_prompt(video, Prompt(frame=60, box=(10, 10, 50, 50)), Scripted())


def test_json_matches_the_published_schema(video):
    import json
    from pathlib import Path

    import jsonschema

    schema = json.loads((Path(__file__).resolve().parents[3] / "app/schemas/tracks.schema.json").read_text())
    track = track_prompt(video, Prompt(frame=20, box=(10, 10, 50, 50)), Scripted(lost_at={24, 18}))
    jsonschema.validate(json.loads(json.dumps(track.to_json(3))), schema)
    bad = track.to_json(3)
    bad["frames"][0]["box"] = [1, 2, 3]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_frames_the_tracker_did_not_see_are_lost_frames_inside_the_track(video):
    tracker = Scripted(lost_at={34}, missing_at={23, 24, 25})
    track = track_prompt(video, Prompt(frame=20, box=(10, 10, 50, 50)), tracker, stride=1, max_frames=16)
    by_frame = {f.frame: f for f in track.frames}
    assert track.lost == [23, 24, 25]  # outside between tracked frames: no box is claimed there
    assert all(by_frame[f].outside and by_frame[f].mask_rle is None for f in (23, 24, 25))
    assert (track.first, track.last) == (5, 33) and track.ended["forward"] == "scripted"
    assert 34 not in track.lost and by_frame[34].outside  # the end is not a lost frame
    assert 23 not in [f.frame for f in track.tracked]


def test_a_track_that_ends_does_not_hide_another_prompts_track(video):
    """Two prompts of one lesion seen twice: the first track ends where the lesion was lost; the second
    prompt's track goes both ways from its own frame, through the frames the first one gave up on."""
    first = track_prompt(video, Prompt(frame=10, box=(10, 10, 50, 50)), Scripted(lost_at={14, 6}), stride=1)
    second = track_prompt(video, Prompt(frame=40, box=(10, 10, 50, 50)), Scripted(lost_at={30, 50}), stride=1)
    assert (first.first, first.last) == (7, 13) and (second.first, second.last) == (31, 49)
    assert second.ended == {"forward": "scripted", "backward": "scripted"}
