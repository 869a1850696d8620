"""Which frames of a track become views: representative, first, last, then spread over the track."""

import numpy as np
import pytest

from app.pipeline.identity import spread_view_frames


def test_views_are_distinct_spread_and_led_by_the_representative():
    frames = np.arange(100, 200)
    sizes = np.ones(100)
    sizes[[10, 40, 70]] = 5.0  # the largest box in three of the slices
    out = spread_view_frames(frames, sizes, n=8)
    assert out[:3] == [(110, "representative"), (100, "first"), (199, "last")]
    got = [f for f, _ in out]
    assert len(got) == len(set(got)) <= 8
    assert {140, 170} <= set(got)  # slice maxima
    assert np.diff(sorted(got)).max() <= 40  # no long stretch of the track without a view


def test_given_representative_short_tracks_and_bad_input():
    assert spread_view_frames(np.array([5, 6]), np.array([1.0, 2.0]), representative=5, n=8) == [
        (5, "representative"), (6, "last")]
    assert spread_view_frames(np.array([5, 6, 7]), np.array([1.0, 2.0, 1.0]), n=3) == [
        (6, "representative"), (5, "first"), (7, "last")]
    with pytest.raises(ValueError):
        spread_view_frames(np.array([], np.int64), np.array([]))
