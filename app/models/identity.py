"""Layer 4 tables: scored candidate pairs (replaced when the stage re-runs) and the physician's
append-only decision log. Lesions are not stored: they are derived from both on every read, so they
can never disagree with the log."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column, Index, UniqueConstraint
from sqlmodel import Field, SQLModel

from app.core.fields import UTCDatetime
from app.models.core import NEVER_REUSE_IDS, utcnow


class IdentityRun(SQLModel, table=True):
    __tablename__ = "identity_run"
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", unique=True, ondelete="CASCADE")
    job_id: int | None = Field(default=None, foreign_key="job.id", ondelete="SET NULL")
    params: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    engine: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    track_ids: list[int] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))
    created_at: datetime = Field(default_factory=utcnow)


class IdentityPair(SQLModel, table=True):
    __tablename__ = "identity_pair"
    __table_args__ = (UniqueConstraint("procedure_id", "a", "b"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    a: int = Field(foreign_key="track.id", ondelete="CASCADE")
    b: int = Field(foreign_key="track.id", ondelete="CASCADE")
    score: float
    components: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    proposal: str = Field(max_length=16)  # auto-merge | review | reject
    reason: str = Field(default="", max_length=500)
    cannot_link_frame: int | None = None
    gap_registry: int = 0
    gap_frames: int = 0
    gap_seconds: float | None = None
    shared_nodes: list[int] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))
    views: list[int] | None = Field(default=None, sa_column=Column(JSON, nullable=True))


class Decision(SQLModel, table=True):
    """Append-only: confirm / reject / undo on a track pair. Never updated or deleted."""

    __table_args__ = (Index("ix_decision_procedure_at", "procedure_id", "id"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", ondelete="CASCADE")
    a: int  # track ids (a < b); not foreign keys, the history outlives re-tracked tracks
    b: int
    # What the physician saw (app/services/identity_state.py track_key): a decision applies only while both
    # tracks still carry these keys; after a re-run it is stale, shown in the log and not applied.
    a_key: str | None = Field(default=None, max_length=80)
    b_key: str | None = Field(default=None, max_length=80)
    action: str = Field(max_length=16)
    user_id: int = Field(foreign_key="user.id")
    at: datetime = Field(default_factory=utcnow)
    note: str = Field(default="", max_length=2000)


class DecisionPublic(SQLModel):
    id: int
    procedure_id: int
    a: int
    b: int
    a_key: str | None
    b_key: str | None
    action: str
    user_id: int
    user: str = ""
    at: UTCDatetime
    note: str
    stale: bool = False
    # In force, but one of its tracks was corrected since (same id, frames changed): worth a second look.
    track_changed: bool = False
