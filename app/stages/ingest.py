"""Ingest: exact frame count and timestamps from the packets, stride, and the frame registry."""

from __future__ import annotations

from app.pipeline.video import scan
from app.stages.base import Followups, Stage, StageContext


def run(ctx: StageContext) -> None:
    ctx.progress(0.05, "reading the video's frame table")
    info, times = scan(ctx.store.video_path())
    stride = ctx.settings.stride_for(info.frame_count)
    ctx.progress(0.6, f"{info.frame_count} frames at {info.fps:.2f} fps; registry stride {stride}")
    ctx.store.save_ingest(info, times, stride)
    ctx.progress(1.0, f"ready: {info.frame_count} frames, {len(range(0, info.frame_count, stride))} in the registry")


def then(ctx: StageContext) -> Followups:
    return [("topology", {})]


def on_failure(ctx: StageContext, error: str) -> None:
    ctx.store.ingest_failed()


STAGE = Stage("ingest", run, then, on_failure)
