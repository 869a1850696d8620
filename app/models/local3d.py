"""Layer 3 table: the local point cloud of a track (files on disk, facts here). Scale is relative."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column
from sqlmodel import Field, SQLModel

from app.core.fields import UTCDatetime
from app.models.core import NEVER_REUSE_IDS, utcnow


class LocalCloudRow(SQLModel, table=True):
    __tablename__ = "local_cloud"
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    track_id: int = Field(foreign_key="track.id", unique=True, ondelete="CASCADE")
    procedure_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    job_id: int | None = Field(default=None, foreign_key="job.id", ondelete="SET NULL")
    ply_file: str = Field(max_length=512)    # relative to the data dir
    viser_file: str = Field(max_length=512)
    point_count: int
    extent: float
    score: float
    feasible: bool
    scale: str = Field(default="relative", max_length=16)
    summary: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    engine_name: str = Field(max_length=64)
    engine_version: str = Field(max_length=64)
    created_at: datetime = Field(default_factory=utcnow)


class LocalCloudPublic(SQLModel):
    track_id: int
    procedure_id: int
    point_count: int
    extent: float
    score: float
    feasible: bool
    scale: str
    summary: dict[str, Any]
    engine_name: str
    engine_version: str
    created_at: UTCDatetime
