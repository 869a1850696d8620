"""Layer 2 tables: lesion prompts (operator boxes or imported VOC boxes), tracks, and per-frame rows."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column, Index
from sqlmodel import Field, SQLModel

from app.core.fields import UTCDatetime
from app.models.core import NEVER_REUSE_IDS, utcnow


class PromptBase(SQLModel):
    frame: int = Field(ge=0, description="video frame index")
    x0: float
    y0: float
    x1: float
    y1: float
    label: str | None = Field(default=None, max_length=120)


class LesionPrompt(PromptBase, table=True):
    __tablename__ = "prompt"
    __table_args__ = (Index("ix_prompt_procedure_frame", "procedure_id", "frame"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", ondelete="CASCADE")
    source: str = Field(default="api", max_length=16)  # api | voc | json
    # The VOC file's unique_id. Kept to show the physician what was imported; never read by a stage.
    unique_id: str | None = Field(default=None, max_length=120)
    created_by: int | None = Field(default=None, foreign_key="user.id")
    created_at: datetime = Field(default_factory=utcnow)


class PromptPublic(PromptBase):
    id: int
    procedure_id: int
    source: str
    unique_id: str | None
    created_by: int | None
    created_at: UTCDatetime
    track_id: int | None = None


class Track(SQLModel, table=True):
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    prompt_id: int | None = Field(default=None, foreign_key="prompt.id", unique=True, ondelete="CASCADE")
    job_id: int | None = Field(default=None, foreign_key="job.id", ondelete="SET NULL")
    first_frame: int | None = None
    representative_frame: int | None = None
    last_frame: int | None = None
    tracked_frames: int = 0
    stride: int = 1
    source_width: int
    source_height: int
    work_width: int
    work_height: int
    quality: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    nodes: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    ended: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    engine_name: str = Field(max_length=64)
    engine_version: str = Field(max_length=64)
    created_at: datetime = Field(default_factory=utcnow)
    # Physician corrections applied to it since it was tracked (app/models/corrections.py); the last one's time.
    corrections: int = 0
    corrected_at: datetime | None = None


class TrackFrameRow(SQLModel, table=True):
    __tablename__ = "track_frame"

    track_id: int = Field(foreign_key="track.id", primary_key=True, ondelete="CASCADE")
    frame: int = Field(primary_key=True)  # video frame index
    x0: float
    y0: float
    x1: float
    y1: float
    score: float
    outside: bool = False
    mask_rle: dict[str, Any] | None = Field(default=None, sa_column=Column(JSON, nullable=True))
    origin: str = Field(default="propagated", max_length=16)  # prompt | keyframe | propagated | interpolated


class TrackPublic(SQLModel):
    id: int
    procedure_id: int
    prompt_id: int | None
    first_frame: int | None
    representative_frame: int | None
    last_frame: int | None
    tracked_frames: int
    stride: int
    source_width: int
    source_height: int
    work_width: int
    work_height: int
    quality: dict[str, Any]
    nodes: dict[str, Any]
    ended: dict[str, Any]
    engine_name: str
    engine_version: str
    created_at: UTCDatetime
    corrections: int = 0
    corrected_at: UTCDatetime | None = None
