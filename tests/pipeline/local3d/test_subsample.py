import pytest

from app.pipeline.local3d.subsample import subsample_interval


def test_short_interval_is_kept_whole():
    assert subsample_interval(10, 20, cap=48) == list(range(10, 21))


def test_long_interval_is_capped_spaced_and_keeps_ends_and_rep():
    picks = subsample_interval(100, 1099, cap=48, keep=(537,))
    assert len(picks) <= 48 and picks == sorted(set(picks))
    assert picks[0] == 100 and picks[-1] == 1099 and 537 in picks
    gaps = [b - a for a, b in zip(picks, picks[1:], strict=False)]
    assert max(gaps) <= 1.5 * (999 / 47) + 1  # snapping the kept frame moves one pick by < half a gap


def test_bad_intervals_fail():
    with pytest.raises(ValueError):
        subsample_interval(5, 4)
    with pytest.raises(ValueError):
        subsample_interval(0, 4, cap=0)
