"""Counting what the truth holds for evaluation: runs of frames in which each lesion is seen
(observations; more than one = re-observed) and the visits of the camera to each place."""

from __future__ import annotations

import numpy as np


def runs(frames: list[int], gap: int) -> list[list[int]]:
    """[first, last] runs of sorted frame indices; gaps up to `gap` frames do not split a run."""
    out: list[list[int]] = []
    for f in frames:
        if out and f - out[-1][1] <= gap + 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out


def lesion_observations(boxes: list[list], lesion_ids: list[str], gap: int, phase: np.ndarray) -> dict:
    seen: dict[str, list[int]] = {u: [] for u in lesion_ids}
    for f, bl in enumerate(boxes):
        for uid, _ in bl:
            seen[uid].append(f)
    out = {}
    for uid in lesion_ids:
        r = runs(seen[uid], gap)
        out[uid] = {
            "frames_visible": len(seen[uid]),
            "observations": [{"first": a, "last": b, "phase": str(phase[a])} for a, b in r],
            "re_observations": max(0, len(r) - 1),
            "seen_on_insertion": any(phase[a] == "insertion" for a, _ in r),
            "seen_on_withdrawal": any(phase[b] != "insertion" for _, b in r),
        }
    return out


def place_visits(arc_length: np.ndarray, bin_mm: float, segments: list[str]) -> list[dict]:
    """Places are arc-length bins; a visit is a run of consecutive frames inside one bin."""
    b = np.floor(arc_length / bin_mm).astype(int)
    places: dict[int, list[list[int]]] = {}
    start = 0
    for f in range(1, len(b) + 1):
        if f == len(b) or b[f] != b[start]:
            places.setdefault(int(b[start]), []).append([start, f - 1])
            start = f
    out = []
    for k in sorted(places):
        v = places[k]
        out.append({"place": k, "s0_mm": k * bin_mm, "s1_mm": (k + 1) * bin_mm,
                    "segment": segments[v[0][0]], "visits": v,
                    "revisit_frames": [a for a, _ in v[1:]]})
    return out
