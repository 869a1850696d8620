"""Layer 1 tables: the current topology run per procedure, its nodes and its revisit events.

Per-frame assignments (three variants x every registry frame) stay in the run's topology.json
artifact and are served from there as compact arrays; the tables hold what is queried."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column, Index
from sqlmodel import Field, SQLModel

from app.core.fields import UTCDatetime
from app.models.core import NEVER_REUSE_IDS, utcnow


class TopologyRun(SQLModel, table=True):
    __tablename__ = "topology_run"
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", unique=True, ondelete="CASCADE")
    job_id: int | None = Field(default=None, foreign_key="job.id", ondelete="SET NULL")
    schema_version: str = Field(max_length=64)
    descriptor_name: str = Field(max_length=64)
    descriptor_version: str = Field(max_length=64)
    stride: int
    registry_size: int
    node_count: int
    reject_count: int
    entry_cut_frame: int
    entry_cut_registry: int
    cut_source: str = Field(max_length=16)
    adopted_variant: str = Field(max_length=32)
    params: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    variant_table: list[dict[str, Any]] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))
    artifact_dir: str = Field(max_length=512)  # relative to the data dir
    created_at: datetime = Field(default_factory=utcnow)


class TopoNode(SQLModel, table=True):
    __tablename__ = "topo_node"

    procedure_id: int = Field(foreign_key="procedure.id", primary_key=True, ondelete="CASCADE")
    node_id: int = Field(primary_key=True)
    first_frame: int
    last_frame: int
    key_frame: int  # the middle view: what the UI shows for the node
    view_frames: list[int] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))


class RevisitEvent(SQLModel, table=True):
    __tablename__ = "revisit_event"
    __table_args__ = (Index("ix_revisit_event_procedure_variant", "procedure_id", "variant", "video_frame"),
                      NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", ondelete="CASCADE")
    variant: str = Field(max_length=32)
    video_frame: int
    registry_index: int
    node_id: int
    gap: int


class NodePublic(SQLModel):
    node_id: int
    first_frame: int
    last_frame: int
    key_frame: int
    view_frames: list[int]


class TopologyPublic(SQLModel):
    procedure_id: int
    schema_version: str
    descriptor_name: str
    descriptor_version: str
    stride: int
    registry_size: int
    node_count: int
    reject_count: int
    entry_cut_frame: int
    entry_cut_registry: int
    cut_source: str
    adopted_variant: str
    params: dict[str, Any]
    variant_table: list[dict[str, Any]]
    created_at: UTCDatetime
