"""Layer 2: prompts (boxes, VOC and prompt files) -> masklets propagated both ways -> lesion tracks
with quality flags and masks (RLE)."""

from app.pipeline.tracking.track import Track, TrackFrame, TrackingCancelled, track_prompt

__all__ = ["Track", "TrackFrame", "TrackingCancelled", "track_prompt"]
