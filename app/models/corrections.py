"""Layer 2 corrections: a track's keyframes (the physician's boxes) and the queue of corrections.

A correction is asked for by a physician and applied by the `tracking.correct` stage in the order the
requests arrived (their ids), one at a time per procedure; every request stays as a row with its
outcome, so that two physicians correcting one track see the same order and what came of each. What
a correction replaced is kept with it (`before`), which is what its undo puts back."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column, Index, LargeBinary, UniqueConstraint
from sqlmodel import Field, SQLModel

from app.core.fields import UTCDatetime
from app.models.core import NEVER_REUSE_IDS, utcnow


class TrackKeyframe(SQLModel, table=True):
    __tablename__ = "track_keyframe"
    __table_args__ = (UniqueConstraint("track_id", "frame"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    track_id: int = Field(foreign_key="track.id", index=True, ondelete="CASCADE")
    frame: int  # video frame index
    x0: float
    y0: float
    x1: float
    y1: float
    kind: str = Field(max_length=16)  # drawn | accepted | split | joined
    created_by: int | None = Field(default=None, foreign_key="user.id")
    created_at: datetime = Field(default_factory=utcnow)


class KeyframePublic(SQLModel):
    id: int
    track_id: int
    frame: int
    x0: float
    y0: float
    x1: float
    y1: float
    kind: str
    created_by: int | None
    created_at: UTCDatetime


class TrackCorrection(SQLModel, table=True):
    __tablename__ = "track_correction"
    __table_args__ = (Index("ix_track_correction_procedure_status", "procedure_id", "status"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", ondelete="CASCADE")
    track_id: int  # not a foreign key: the history outlives a joined or re-tracked track
    action: str = Field(max_length=16)  # keyframe | accept | delete_keyframe | end | split | join | undo
    frame: int | None = None
    box: list[float] | None = Field(default=None, sa_column=Column(JSON, nullable=True))
    params: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    status: str = Field(default="pending", max_length=16)  # pending | running | done | failed
    message: str = Field(default="", max_length=500)
    tracks: list[int] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))  # what it left
    undone_by: int | None = None  # the undo correction that put `before` back
    before: bytes | None = Field(default=None, sa_column=Column(LargeBinary, nullable=True))  # zstd JSON
    user_id: int = Field(foreign_key="user.id")
    job_id: int | None = Field(default=None, foreign_key="job.id", ondelete="SET NULL")
    created_at: datetime = Field(default_factory=utcnow)
    finished_at: datetime | None = None


class CorrectionPublic(SQLModel):
    id: int
    procedure_id: int
    track_id: int
    action: str
    frame: int | None
    box: list[float] | None
    params: dict[str, Any]
    status: str
    message: str
    tracks: list[int]
    undone_by: int | None
    user_id: int
    user: str = ""
    job_id: int | None
    created_at: UTCDatetime
    finished_at: UTCDatetime | None
