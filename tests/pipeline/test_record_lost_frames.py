"""The record says where a track did not see its lesion: lost frames between tracked ones, never the
frames where it ended."""

from __future__ import annotations

from app.pipeline.record import _track_entry


def _frame(f, outside):
    return {"frame": f, "box": [0, 0, 10, 10], "score": 0.0 if outside else 0.9, "outside": outside}


def test_lost_intervals_are_the_unseen_frames_inside_the_track():
    frames = [_frame(4, True)] + [_frame(f, f in (8, 9, 10, 14)) for f in range(5, 17)] + [_frame(17, True)]
    track = {"id": 3, "prompt": None, "frames": frames, "first": 5, "last": 16, "representative": 6,
             "quality": {"flags": []}}
    entry = _track_entry(track, None, None, lambda f: f / 25, stride=1)
    assert entry["lost_intervals"] == [[8, 10], [14, 14]]
    assert entry["intervals"] == [[5, 7], [11, 13], [15, 16]] and entry["tracked_frames"] == 8
