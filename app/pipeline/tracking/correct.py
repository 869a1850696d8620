"""Layer 2 corrections: a physician's keyframes re-propagate the tracker over the stretch they bound.

A track's keyframes are its prompt and every box a physician saved (or accepted) on one of its frames.
A change at a keyframe touches only the stretches between it and its neighbouring keyframes. Between
two keyframes the tracker runs forward from the earlier one and backward from the later one; where both
see the lesion their boxes are blended, each weighted by how near its keyframe is and by the tracker's
score there, so each keyframe's box holds at its own frame and the two runs meet smoothly. A frame neither run sees, between two boxes a
physician vouched for, is interpolated linearly between them (and says so in its origin). Beyond the
outer keyframes the tracker runs outward until it loses the lesion, as a prompt's track does. Frames
outside the touched stretches are returned as they were.

Every frame carries its origin: `prompt`, `keyframe` (a physician's box), `propagated` (the tracker's)
or `interpolated`."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from app.pipeline.tracking.masks import rle_decode, rle_encode
from app.pipeline.tracking.quality import QualityParams, frame_stats, quality_flags, representative_frame
from app.pipeline.tracking.track import Track, TrackFrame, TrackingCancelled, _propagate, _scaled_box
from app.values import Box, MaskletFrame

ORIGINS = ("prompt", "keyframe", "propagated", "interpolated")
PHYSICIAN_END = "physician"  # Track.ended's reason where a physician ended the track
MIN_SCORE = 1e-3  # a run's weight never drops to nothing: where both runs are unsure, nearness decides


@dataclass(frozen=True)
class Keyframe:
    frame: int  # video frame index, on the track's stride grid
    box: Box  # source pixels
    origin: str = "keyframe"  # prompt | keyframe


class FrameSource(Protocol):
    """Frames at the tracker's working width, as app.pipeline.video.VideoFrames gives them."""

    source_size: tuple[int, int]
    frame_count: int

    def frames(self, start: int, stop: int, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]: ...

    def backward(self, start: int, stop: int, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]: ...


@dataclass
class _Run:
    """One direction's frames: index -> (masklet frame in working pixels, working rgb)."""

    seen: dict[int, tuple[MaskletFrame, np.ndarray]]
    lost_at: int | None  # the frame it lost the lesion on (the run ends there), or None
    reason: str | None
    scale: float  # working pixels per source pixel


def stretches(keyframes: Sequence[int], changed: Sequence[int]) -> list[tuple[int | None, int | None]]:
    """The (earlier, later) keyframe pairs whose stretch a change at `changed` frames touches; None
    stands for the track's open end on that side. A changed frame that is a keyframe touches the
    stretch on each side of it; one that is not (a deleted keyframe) the stretch that now spans it."""
    keys = sorted(set(keyframes))
    out: set[tuple[int | None, int | None]] = set()
    for c in changed:
        before = max((k for k in keys if k < c), default=None)
        after = min((k for k in keys if k > c), default=None)
        if c in keys:
            out.update({(before, c), (c, after)})
        else:
            out.add((before, after))
    return sorted(out, key=lambda s: -1 if s[0] is None else s[0])


def _run(tracker: Any, source: Iterator[tuple[int, np.ndarray]], box: Box, direction: str, source_width: int,
         cancelled: Callable[[], bool] | None, step: Callable[[], None]) -> _Run:
    pending: list[tuple[int, np.ndarray]] = []
    first = next(source, None)
    if first is None:
        return _Run({}, None, None, 1.0)
    scale = first[1].shape[1] / source_width  # the decoder never enlarges a frame past its source size

    def feed() -> Iterator[np.ndarray]:
        for index, rgb in itertools.chain([first], source):
            if cancelled is not None and cancelled():
                raise TrackingCancelled("re-propagation cancelled")
            pending.append((index, rgb))
            yield rgb

    seen: dict[int, tuple[MaskletFrame, np.ndarray]] = {}
    for result in _propagate(tracker, feed(), _scaled_box(box, scale), direction):
        index, rgb = pending.pop(0)
        step()
        if result.lost:
            return _Run(seen, index, result.reason or "lost", scale)
        if not result.missing:
            seen[index] = (result, rgb)
    return _Run(seen, None, None, scale)


def _frame(index: int, result: MaskletFrame, scale: float, origin: str, box: Box | None = None) -> TrackFrame:
    return TrackFrame(frame=index, box=box if box is not None else _scaled_box(result.box, 1 / scale),
                      score=float(result.score), outside=False, origin=origin,
                      mask_rle=None if result.mask is None else rle_encode(result.mask))


def _lerp(a: Box, b: Box, w: float) -> Box:
    return tuple((1 - w) * float(x) + w * float(y) for x, y in zip(a, b, strict=True))  # type: ignore[return-value]


def _between(p: Keyframe, q: Keyframe, fwd: _Run, bwd: _Run, stride: int) -> list[TrackFrame]:
    out = []
    for t in range(p.frame + stride, q.frame, stride):
        w = (t - p.frame) / (q.frame - p.frame)
        f, b = fwd.seen.get(t), bwd.seen.get(t)
        if f and b:
            # Each run counts by its nearness to its keyframe and by how sure the tracker is there (its
            # score: how alike the box looks to its keyframe's): a run that drifted onto the wall gives way.
            sf, sb = max(float(f[0].score), MIN_SCORE), max(float(b[0].score), MIN_SCORE)
            wb = w * sb / ((1 - w) * sf + w * sb)
            box = _lerp(_scaled_box(f[0].box, 1 / fwd.scale), _scaled_box(b[0].box, 1 / bwd.scale), wb)
            near, run = (f[0], fwd) if wb < 0.5 else (b[0], bwd)
            frame = _frame(t, near, run.scale, "propagated", box)
            frame.score = (1 - wb) * sf + wb * sb
        elif f:
            frame = _frame(t, f[0], fwd.scale, "propagated")
        elif b:
            frame = _frame(t, b[0], bwd.scale, "propagated")
        else:
            frame = TrackFrame(frame=t, box=_lerp(p.box, q.box, w), score=0.0, outside=False, origin="interpolated")
        out.append(frame)
    return out


def _outward(start: Keyframe, run: _Run) -> list[TrackFrame]:
    frames = [_frame(i, r, run.scale, "propagated") for i, (r, _) in run.seen.items() if i != start.frame]
    if run.lost_at is not None:
        frames.append(TrackFrame(frame=run.lost_at, box=start.box, score=0.0, outside=True, origin="propagated"))
    return frames


def repropagate(source: FrameSource, tracker: Any, track: Track, keyframes: Sequence[Keyframe],
                changed: Sequence[int], max_frames: int = 900,
                progress: Callable[[int, int], None] | None = None,
                cancelled: Callable[[], bool] | None = None,
                quality_params: QualityParams = QualityParams()) -> Track:
    """`track` with the stretches that a change at `changed` frames touches propagated again from
    `keyframes` (the prompt's included); frames elsewhere are kept as they were. A side the physician
    ended (`track.ended[side] == "physician"`) is not propagated beyond the track's end there."""
    stride = track.stride
    keys = {k.frame: k for k in keyframes}
    work = list(stretches(list(keys), changed))
    bound = sum(_stretch_bound(track, s, stride, max_frames) for s in work)
    done = 0

    def step() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, max(bound, 1))

    width = source.source_size[0]
    frames = {f.frame: f for f in track.frames}
    ended = dict(track.ended)
    for p, q in work:
        lo, hi = _span(track, p, q, stride, max_frames, source.frame_count)
        for index in [i for i in frames if lo <= i <= hi]:
            del frames[index]
        if p is not None and q is not None:
            fwd = _run(tracker, source.frames(p, q + 1, stride), keys[p].box, "forward", width, cancelled, step)
            bwd = _run(tracker, source.backward(q, p - 1, stride), keys[q].box, "backward", width, cancelled, step)
            runs, new = [fwd, bwd], _between(keys[p], keys[q], fwd, bwd, stride)
        elif p is not None:
            run = _run(tracker, source.frames(p, hi + 1, stride), keys[p].box, "forward", width, cancelled, step)
            runs, new = [run], _outward(keys[p], run)
            ended["forward"] = _end_reason(run, hi, track.ended.get("forward"), source.frame_count, stride)
        else:
            run = _run(tracker, source.backward(q, lo - 1, stride), keys[q].box, "backward", width, cancelled, step)
            runs, new = [run], _outward(keys[q], run)
            ended["backward"] = _end_reason(run, lo, track.ended.get("backward"), source.frame_count, stride,
                                            back=True)
        for key in (p, q):
            if key is not None:
                # A keyframe's mask is the one its own run segmented there (the box is the physician's).
                own = next((r.seen[key][0] for r in runs if key in r.seen), None)
                new.append(_key_frame(keys[key], own))
        frames.update({f.frame: f for f in new})
    ordered = [frames[i] for i in sorted(frames)]
    return _summarised(track, ordered, ended, quality_params, source)


def _key_frame(key: Keyframe, result: MaskletFrame | None) -> TrackFrame:
    mask = None if result is None or result.mask is None else rle_encode(result.mask)
    return TrackFrame(frame=key.frame, box=key.box, score=1.0 if result is None else float(result.score),
                      outside=False, origin=key.origin, mask_rle=mask)


def _span(track: Track, p: int | None, q: int | None, stride: int, max_frames: int,
          frame_count: int) -> tuple[int, int]:
    """The frames a stretch replaces, both ends included."""
    if p is not None and q is not None:
        return p, q
    if p is not None:
        hi = p + stride * (max_frames - 1)
        if track.ended.get("forward") == PHYSICIAN_END and track.last is not None:
            hi = max(p, track.last)
        return p, min(hi, frame_count - 1)
    lo = q - stride * (max_frames - 1)
    if track.ended.get("backward") == PHYSICIAN_END and track.first is not None:
        lo = min(q, track.first)
    return max(lo, q % stride), q


def _stretch_bound(track: Track, s: tuple[int | None, int | None], stride: int, max_frames: int) -> int:
    p, q = s
    if p is not None and q is not None:
        return 2 * ((q - p) // stride + 1)
    return max_frames


def _end_reason(run: _Run, limit: int, before: str | None, frame_count: int, stride: int, back: bool = False) -> str:
    if run.lost_at is not None:
        return run.reason or "lost"
    if before == PHYSICIAN_END:
        return PHYSICIAN_END
    at_video_end = limit - stride < 0 if back else limit + stride >= frame_count
    return "video_bounds" if at_video_end else "max_frames"


def _summarised(track: Track, frames: list[TrackFrame], ended: dict, params: QualityParams,
                source: FrameSource) -> Track:
    """First, last, representative frame and quality flags of the corrected frames. The frames' look is
    measured again on every tracked frame (the flags describe the track as it now is)."""
    tracked = [f for f in frames if not f.outside]
    stats = []
    boxes = {f.frame: f for f in tracked}
    if tracked:
        for index, rgb in source.frames(tracked[0].frame, tracked[-1].frame + 1, track.stride):
            f = boxes.get(index)
            if f is not None:
                mask = None if f.mask_rle is None else rle_decode(f.mask_rle)
                stats.append(frame_stats(index, rgb, _scaled_box(f.box, rgb.shape[1] / source.source_size[0]),
                                         mask, params))
    return replace(track, frames=frames, first=tracked[0].frame if tracked else None,
                   last=tracked[-1].frame if tracked else None,
                   representative=representative_frame(stats, params) if stats else None,
                   quality=quality_flags(stats, params) if stats else track.quality, ended=ended)


# --- end, split, join --------------------------------------------------------------------------------


def end_track(track: Track, at: int, direction: str) -> Track:
    """The track without its frames after `at` (forward) or before it (backward), ended there by the
    physician. `at` stays a tracked frame."""
    keep = [f for f in track.frames if (f.frame <= at if direction == "forward" else f.frame >= at)]
    ended = {**track.ended, direction: PHYSICIAN_END}
    tracked = [f.frame for f in keep if not f.outside]
    return replace(track, frames=keep, ended=ended, first=min(tracked, default=None), last=max(tracked, default=None),
                   representative=track.representative if track.representative in tracked else
                   (tracked[len(tracked) // 2] if tracked else None))


def split_track(track: Track, at: int) -> tuple[Track, Track]:
    """The frames before `at` and those from `at` on, as two tracks, each ended by the physician where
    it was cut."""
    before = end_track(track, at - track.stride, "forward")
    after = end_track(track, at, "backward")
    return before, after


def join_frames(a: Track, b: Track) -> list[TrackFrame]:
    """The frames of two tracks that follow one another (a's last tracked frame before b's first), the
    end frames between them dropped; ValueError where they overlap."""
    if a.first is None or b.first is None or a.last is None:
        raise ValueError("a track without tracked frames cannot be joined")
    if (a.stride != b.stride) or (a.first - b.first) % a.stride:
        raise ValueError("the tracks are on different frame grids")
    if b.first <= a.last:
        raise ValueError(f"the tracks overlap (frames {b.first}-{min(a.last, b.last)}): one appearance "
                         "cannot be tracked twice in the same frames")
    return [f for f in a.frames if f.frame <= a.last] + [f for f in b.frames if f.frame >= b.first]


# --- what a correction may ask for ---------------------------------------------------------------


class CorrectionRefused(ValueError):
    """A correction that cannot apply to the track as it stands; the message says why."""


def check_frame(track_id: int, frames: Sequence[tuple[int, bool]], stride: int, frame: int, frame_count: int,
                tracked: bool = False) -> None:
    """`frame` must be in the video, inside the track's frames (its end frames included) and on its
    frame grid; `tracked`: a frame where the track has a box (not lost, not an end)."""
    if not 0 <= frame < frame_count:
        raise CorrectionRefused(f"frame {frame} is outside the video (0-{frame_count - 1})")
    if not frames:
        raise CorrectionRefused(f"track {track_id} has no frames")
    lo, hi = frames[0][0], frames[-1][0]
    if not lo <= frame <= hi:
        raise CorrectionRefused(f"frame {frame} is outside track {track_id} (frames {lo}-{hi})")
    if (frame - lo) % stride:
        raise CorrectionRefused(f"frame {frame} is not on track {track_id}'s frame grid (every {stride} frames "
                                f"from {lo})")
    if tracked and dict(frames).get(frame, True):
        raise CorrectionRefused(f"track {track_id} has no box at frame {frame} (the lesion is lost or the "
                                "track ends there)")


def check_split(track_id: int, frames: Sequence[tuple[int, bool]], frame: int) -> None:
    seen = [f for f, outside in frames if not outside]
    if not seen or frame <= seen[0]:
        raise CorrectionRefused(f"track {track_id} cannot be split at frame {frame}: its first tracked frame is "
                                f"{seen[0] if seen else None}, and both parts need one")
