"""Frames of a procedure as JPEG, by registry index (what the viewer scrubs through)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from app.api.deps import ProcedureDep, SettingsDep
from app.api.schemas import binary
from app.media.frames import frame_jpeg
from app.pipeline.video import VideoError
from app.services.artifacts import frame_cache

router = APIRouter(prefix="/api", tags=["frames"])


@router.get("/procedures/{procedure_id}/frames/{registry_index}.jpg", response_class=Response,
            responses=binary("image/jpeg", "the decoded frame"))
async def read_frame(procedure: ProcedureDep, registry_index: int, settings: SettingsDep,
                     width: int | None = Query(None, ge=32, le=4096)) -> Response:
    """The exact decoded frame registry_index * stride (optionally scaled to `width`)."""
    video_frame = registry_index * procedure.stride
    if registry_index < 0 or video_frame >= procedure.frame_count:
        raise HTTPException(status_code=404, detail=f"registry index {registry_index} is outside the procedure")
    cache = frame_cache(settings, procedure)
    try:
        jpeg = await run_in_threadpool(frame_jpeg, settings.data_dir / procedure.video_file, cache,
                                       video_frame, width, procedure.stride)
    except (IndexError, VideoError) as exc:
        raise HTTPException(status_code=404, detail=str(exc)) from exc
    return Response(jpeg.data, media_type="image/jpeg", headers={
        # Patient images stay out of browser and proxy caches; the frame pack and the JPEG cache make a
        # re-request cheap. X-Frame-Source says which served it (pack, cache, decoded).
        "Cache-Control": "no-store", "X-Video-Frame": str(video_frame), "X-Frame-Source": jpeg.source})
