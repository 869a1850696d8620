"""Path-parameter types: ids and frame indices that a signed 64-bit column can hold (a larger one is a
422, not an OverflowError). Text limits and types are in app/core/fields.py."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path

from app.core.fields import INT64_MAX

DbId = Annotated[int, Path(ge=1, le=INT64_MAX, description="a row id")]
FrameIndex = Annotated[int, Path(ge=0, le=INT64_MAX, description="a video frame index")]
