"""Layer 2: a prompt box becomes a lesion track by propagating a tracker forward and backward.

Only the interval around the prompt frame is decoded (with keyframe seeking), at the tracker's working
width; boxes go out in source pixels and frames as video frame indices. Propagation ends where the
tracker says the target is lost; that frame is kept with `outside: true` (the CVAT convention for the
end of a track), nothing after it. Frames the tracker bridged without seeing the lesion (a few frames
of blur or fluid between frames where it is confident) are `outside: true` inside the track: its lost
frames (`lost_frames`). A lesion seen again later is a new track, seeded by a new prompt."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.engines.base import StreamingPropagation, describe_engine
from app.pipeline.tracking.masks import rle_encode
from app.pipeline.tracking.prompts import Prompt
from app.pipeline.tracking.quality import (
    FrameStats,
    QualityParams,
    frame_stats,
    quality_flags,
    representative_frame,
)
from app.pipeline.video import VideoFrames
from app.values import Box, MaskletFrame


class TrackingCancelled(RuntimeError):
    pass


@dataclass
class TrackFrame:
    frame: int  # video frame index
    box: Box  # source pixels
    score: float
    outside: bool
    mask_rle: dict | None = None  # working resolution, COCO uncompressed RLE
    origin: str = "propagated"  # prompt | keyframe | propagated | interpolated (app/pipeline/tracking/correct.py)

    def to_json(self) -> dict:
        return {"frame": int(self.frame), "box": [round(float(v), 2) for v in self.box],
                "score": round(float(self.score), 4), "outside": bool(self.outside)}


@dataclass
class Track:
    prompt: Prompt
    frames: list[TrackFrame]
    first: int | None
    representative: int | None
    last: int | None
    quality: dict
    engine: dict
    stride: int = 1
    source_size: tuple[int, int] = (0, 0)  # (width, height) of the video
    work_size: tuple[int, int] = (0, 0)  # (width, height) the tracker saw; masks are this size
    ended: dict = field(default_factory=dict)  # direction -> lost reason | max_frames | video_bounds
    nodes: Any = None  # Layer 1 node context, attached by the store that saves the track

    @property
    def tracked(self) -> list[TrackFrame]:
        return [f for f in self.frames if not f.outside]

    @property
    def lost(self) -> list[int]:
        return lost_frames([f.to_json() for f in self.frames])

    def to_json(self, track_id: Any = None) -> dict:
        """The track as a run directory's tracks.json holds it (masks are separate: see masks_json)."""
        out = {"id": track_id, "prompt": self.prompt.to_json(),
               "frames": [f.to_json() for f in self.frames], "first": self.first,
               "representative": self.representative, "last": self.last, "quality": self.quality,
               "engine": self.engine, "stride": self.stride, "source_size": list(self.source_size),
               "work_size": list(self.work_size), "ended": self.ended}
        if self.nodes is not None:
            out["nodes"] = self.nodes
        return out

    def masks_json(self) -> dict:
        """{"size": [h, w] of the masks, "frames": {video frame: RLE}} for tracked frames with a mask."""
        return {"size": [self.work_size[1], self.work_size[0]],
                "frames": {str(f.frame): f.mask_rle for f in self.frames if f.mask_rle is not None}}


def lost_frames(frames: list[dict]) -> list[int]:
    """The frames inside a track (between its first and last tracked frame) where the tracker did not
    see the lesion: `outside` there can only be a bridged frame, never the track's end."""
    seen = [f["frame"] for f in frames if not f["outside"]]
    if not seen:
        return []
    return [f["frame"] for f in frames if f["outside"] and seen[0] < f["frame"] < seen[-1]]


# --- propagation -----------------------------------------------------------------------------------


def _propagate(tracker: Any, frames: Iterator[np.ndarray], box: Box, direction: str) -> Iterator[MaskletFrame]:
    if isinstance(tracker, StreamingPropagation):
        yield from tracker.propagate_iter(frames, box, direction)
    else:  # a plain Tracker wants a list
        yield from tracker.propagate(list(frames), box, direction)


def track_prompt(video_path: Path, prompt: Prompt, tracker: Any, stride: int = 1, max_frames: int = 900,
                 progress: Callable[[int, int], None] | None = None,
                 cancelled: Callable[[], bool] | None = None,
                 quality_params: QualityParams = QualityParams(),
                 work_width: int | None = None) -> Track:
    """Propagate `tracker` from the prompt frame both ways over frames on the prompt's stride grid.

    max_frames bounds the frames tracked per direction (prompt frame included). progress(done, bound)
    is called per tracked frame; cancelled() is polled per frame and raises TrackingCancelled."""
    if stride < 1:
        raise ValueError("stride must be >= 1")
    width = work_width or getattr(tracker, "work_width", None)
    with VideoFrames(video_path, width) as video:
        if not 0 <= prompt.frame < video.frame_count:
            raise ValueError(f"prompt frame {prompt.frame} is outside the video (0..{video.frame_count - 1})")
        src_w, src_h = video.source_size
        bound = 2 * max_frames - 1
        done = 0
        records: dict[int, tuple[MaskletFrame, FrameStats | None]] = {}
        work_size = (src_w, src_h)
        ended: dict[str, str] = {}
        for direction in ("forward", "backward"):
            if direction == "forward":
                source = video.frames(prompt.frame, prompt.frame + stride * max_frames, stride)
            else:
                source = video.backward(prompt.frame, prompt.frame - stride * max_frames, stride)
            pending: list[tuple[int, np.ndarray]] = []

            def feed(source=source, pending=pending):
                for index, rgb in source:
                    if cancelled is not None and cancelled():
                        raise TrackingCancelled(f"tracking of prompt at frame {prompt.frame} cancelled")
                    pending.append((index, rgb))
                    yield rgb

            n = 0
            reason = "video_bounds"
            for result in _propagate_scaled(tracker, feed(), prompt.box, direction, video):
                index, rgb = pending.pop(0)
                work_size = (rgb.shape[1], rgb.shape[0])
                n += 1
                if direction == "backward" and n == 1:
                    continue  # the prompt frame was recorded going forward
                seen = not (result.lost or result.missing)
                stats = frame_stats(index, rgb, result.box, result.mask, quality_params) if seen else None
                records[index] = (result, stats)
                done += 1
                if progress is not None:
                    progress(done, bound)
                if result.lost:
                    reason = result.reason or "lost"
                    break
            else:
                if n >= max_frames:
                    reason = "max_frames"
            ended[direction] = reason
    scale = work_size[0] / src_w
    frames, stats = [], []
    for index in sorted(records):
        result, st = records[index]
        unseen = bool(result.lost or result.missing)
        frames.append(TrackFrame(frame=index, box=_scaled_box(result.box, 1 / scale), score=float(result.score),
                                 outside=unseen, mask_rle=None if unseen or result.mask is None else rle_encode(result.mask),
                                 origin="prompt" if index == prompt.frame else "propagated"))
        if st is not None:
            stats.append(st)
    tracked = [f.frame for f in frames if not f.outside]
    quality = quality_flags(stats, quality_params)
    return Track(prompt=prompt, frames=frames, first=min(tracked) if tracked else None,
                 representative=representative_frame(stats, quality_params),
                 last=max(tracked) if tracked else None, quality=quality,
                 engine=describe_engine(tracker),
                 stride=stride, source_size=(src_w, src_h), work_size=work_size, ended=ended)


def _propagate_scaled(tracker: Any, frames: Iterator[np.ndarray], box: Box, direction: str,
                      video: VideoFrames) -> Iterator[MaskletFrame]:
    """Scale the source-pixel prompt box to the working width once the first frame is decoded."""
    first = next(frames, None)
    if first is None:
        return
    scale = first.shape[1] / video.source_size[0]

    def chained():
        yield first
        yield from frames

    yield from _propagate(tracker, chained(), _scaled_box(box, scale), direction)


def _scaled_box(box: Box, scale: float) -> Box:
    return tuple(float(v) * scale for v in box)  # type: ignore[return-value]
