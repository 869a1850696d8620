"""Proposals of other sightings of a tracked lesion (app/pipeline/proposals): a frame, a box and a
score, kept until a physician accepts (it becomes a prompt) or dismisses it (remembered, so that the
place is never proposed again). They belong to the prompt whose track was searched, so a dismissal
outlives the re-tracking of that prompt."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column, Index
from sqlmodel import Field, SQLModel

from app.core.fields import UTCDatetime
from app.models.core import NEVER_REUSE_IDS, utcnow

STATUSES = ("pending", "accepted", "dismissed")


class SightingProposal(SQLModel, table=True):
    __tablename__ = "sighting_proposal"
    __table_args__ = (Index("ix_sighting_proposal_source_status", "source_prompt_id", "status"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    source_prompt_id: int = Field(foreign_key="prompt.id", ondelete="CASCADE")
    track_id: int | None = Field(default=None, foreign_key="track.id", ondelete="SET NULL")
    frame: int
    x0: float
    y0: float
    x1: float
    y1: float
    score: float
    components: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    node: int | None = None
    rank: int
    status: str = Field(default="pending", max_length=16)
    decided_by: int | None = Field(default=None, foreign_key="user.id")
    decided_at: datetime | None = None
    # The prompt an accept made (one at most: accepting again returns it).
    prompt_id: int | None = Field(default=None, foreign_key="prompt.id", unique=True, ondelete="SET NULL")
    engine: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    job_id: int | None = Field(default=None, foreign_key="job.id", ondelete="SET NULL")
    created_at: datetime = Field(default_factory=utcnow)


class ProposalPublic(SQLModel):
    id: int
    procedure_id: int
    source_prompt_id: int
    track_id: int | None
    frame: int
    box: list[float]
    score: float
    components: dict[str, float | None]
    node: int | None
    rank: int
    status: str
    decided_by: str | None = Field(description="email of the physician who accepted or dismissed it")
    decided_at: UTCDatetime | None
    prompt_id: int | None
    created_at: UTCDatetime
