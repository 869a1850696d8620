"""Which frames of a track interval get reconstructed: never the whole procedure, at most a cap."""

from __future__ import annotations

import numpy as np


def subsample_interval(first: int, last: int, cap: int = 48, keep: tuple[int, ...] = ()) -> list[int]:
    """Linearly spaced frame indices in [first, last] (both ends included), at most `cap` of them,
    always containing the indices in `keep` (e.g. the representative frame) that fall inside.

    A kept index replaces its nearest spaced neighbour, so the count never exceeds the cap."""
    if last < first:
        raise ValueError(f"empty interval [{first}, {last}]")
    if cap < 1:
        raise ValueError(f"cap must be >= 1, got {cap}")
    n = last - first + 1
    if n <= cap:
        return list(range(first, last + 1))
    picks = np.unique(np.round(np.linspace(first, last, cap)).astype(int)).tolist()
    for k in keep:
        if first <= k <= last and k not in picks:
            j = int(np.argmin([abs(p - k) for p in picks]))
            picks[j] = k
    return sorted(set(picks))
