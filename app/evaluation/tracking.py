"""Layer 2 evaluation against ground-truth lesion boxes (given as arguments; nothing here is read by
the pipeline).

gt: {video frame: [(lesion_id, (x0, y0, x1, y1)), ...]} for every frame evaluated (frames where no
lesion is visible map to []). Tracks: Track objects or their to_json() dicts. Only tracked frames
(outside == false) count. Each track is attributed to the lesion it overlaps most often (by summed
IoU); an appearance is a maximal run of a lesion's visible frames on the stride grid."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from app.values import Box, box_iou  # noqa: F401 (re-exported)


def _frames_of(track: Any) -> list[tuple[int, Box]]:
    frames = track["frames"] if isinstance(track, dict) else [f.to_json() for f in track.frames]
    return [(int(f["frame"]), tuple(f["box"])) for f in frames if not f["outside"]]


def appearances(gt: Mapping[int, Sequence[tuple[Any, Box]]], stride: int = 1,
                max_gap: int | None = None) -> dict[Any, list[list[int]]]:
    """lesion id -> list of appearances (sorted frame lists); a gap over max_gap (default stride)
    between visible frames starts a new appearance."""
    gap = stride if max_gap is None else max_gap
    seen: dict[Any, list[int]] = defaultdict(list)
    for frame in sorted(gt):
        for lesion, _ in gt[frame]:
            seen[lesion].append(frame)
    out: dict[Any, list[list[int]]] = {}
    for lesion, frames in seen.items():
        runs: list[list[int]] = [[frames[0]]]
        for f in frames[1:]:
            if f - runs[-1][-1] > gap:
                runs.append([f])
            else:
                runs[-1].append(f)
        out[lesion] = runs
    return out


def first_appearance(runs: Sequence[Sequence[int]], min_frames: int = 1) -> Sequence[int] | None:
    """A lesion's first appearance of at least `min_frames` visible frames (None if it has none).
    min_frames=1 is the strict reading of "a lesion's first appearance"; a larger value skips the
    glimpses of a frame or two that no one could box and prompt before the lesion is gone again."""
    return next((r for r in runs if len(r) >= min_frames), None)


@dataclass
class TrackingReport:
    tracks: int
    tracked_frames: int
    mean_iou: float  # over tracked frames, IoU with the attributed lesion's GT box (0 where absent)
    median_iou: float
    outside_gt_fraction: float  # tracked frames whose box overlaps no GT box of that frame
    drift_frames: int  # tracked frames after / before the attributed lesion is visible
    tracks_per_lesion: dict  # lesion -> number of tracks attributed (fragmentation)
    coverage: dict  # lesion -> [covered share of each appearance's visible frames]
    per_track: list  # [{track, lesion, frames, mean_iou, outside, drift}]

    def to_json(self) -> dict:
        return asdict(self)


def evaluate_tracks(tracks: Sequence[Any], gt: Mapping[int, Sequence[tuple[Any, Box]]],
                    stride: int = 1) -> TrackingReport:
    apps = appearances(gt, stride)
    per_track = []
    all_iou: list[float] = []
    outside = 0
    drift = 0
    covered: dict[Any, set[int]] = defaultdict(set)
    per_lesion: dict[Any, int] = defaultdict(int)
    for t_index, track in enumerate(tracks):
        frames = _frames_of(track)
        votes: dict[Any, float] = defaultdict(float)
        for f, box in frames:
            for lesion, g in gt.get(f, ()):
                votes[lesion] += box_iou(box, g)
        lesion = max(votes, key=votes.get) if votes and max(votes.values()) > 0 else None
        ious, t_out, t_drift = [], 0, 0
        for f, box in frames:
            boxes = gt.get(f, ())
            if not any(box_iou(box, g) > 0 for _, g in boxes):
                t_out += 1
            mine = [g for lid, g in boxes if lid == lesion]
            if lesion is not None and not mine:
                t_drift += 1
            iou = max((box_iou(box, g) for g in mine), default=0.0)
            ious.append(iou)
            if iou > 0:
                covered[lesion].add(f)
        if lesion is not None:
            per_lesion[lesion] += 1
        all_iou.extend(ious)
        outside += t_out
        drift += t_drift
        per_track.append({"track": track.get("id", t_index) if isinstance(track, dict) else t_index,
                          "lesion": lesion, "frames": len(frames),
                          "mean_iou": float(np.mean(ious)) if ious else 0.0,
                          "outside": t_out, "drift": t_drift})
    coverage = {lesion: [len(covered[lesion] & set(run)) / len(run) for run in runs]
                for lesion, runs in apps.items()}
    n = len(all_iou)
    return TrackingReport(
        tracks=len(tracks), tracked_frames=n,
        mean_iou=float(np.mean(all_iou)) if n else 0.0,
        median_iou=float(np.median(all_iou)) if n else 0.0,
        outside_gt_fraction=outside / n if n else 0.0, drift_frames=drift,
        tracks_per_lesion={str(k): v for k, v in per_lesion.items()},
        coverage={str(k): v for k, v in coverage.items()}, per_track=per_track)


def seeded_coverage(track: Any, gt: Mapping[int, Sequence[tuple[Any, Box]]], lesion: Any,
                    appearance: Sequence[int]) -> float:
    """Share of one appearance's visible frames that `track` covers with a box overlapping the lesion."""
    frames = dict(_frames_of(track))
    hit = 0
    for f in appearance:
        box = frames.get(f)
        if box is not None and any(lid == lesion and box_iou(box, g) > 0 for lid, g in gt.get(f, ())):
            hit += 1
    return hit / len(appearance) if appearance else 0.0
