"""Foundation tables: users, procedures, jobs, the frame registry and audit events."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import JSON, Column, Index, UniqueConstraint
from sqlmodel import Field, SQLModel

from app.core.fields import PASSWORD_MAX, Email, Name, Text, UTCDatetime

# Named constraints so that Alembic batch migrations on SQLite can drop and alter them.
SQLModel.metadata.naming_convention = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(UTC)


# Ids are never handed out twice: without AUTOINCREMENT SQLite reuses the highest id after a delete,
# and a reused id would show a deleted record's cached frames or carry a physician's decision over.
NEVER_REUSE_IDS = {"sqlite_autoincrement": True}


def new_uid() -> str:
    return uuid.uuid4().hex


class Role(StrEnum):
    physician = "physician"
    reviewer = "reviewer"  # read-only
    admin = "admin"


class UserBase(SQLModel):
    email: str = Field(max_length=255, index=True, unique=True)
    full_name: str = Field(default="", max_length=255)
    role: Role = Field(default=Role.physician)
    is_active: bool = True


class User(UserBase, table=True):
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    hashed_password: str
    created_at: datetime = Field(default_factory=utcnow)


class UserCreate(UserBase):
    email: Email
    full_name: Name = ""
    password: Text(PASSWORD_MAX, min_length=8)


class UserPublic(UserBase):
    id: int


class ProcedureStatus(StrEnum):
    ingesting = "ingesting"
    ready = "ready"
    failed = "failed"


class ProcedureBase(SQLModel):
    name: str = Field(max_length=255)


class Procedure(ProcedureBase, table=True):
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    # Names the procedure's artifact folder and caches: it dies with the record, unlike a row id.
    uid: str = Field(default_factory=new_uid, max_length=32, unique=True)
    owner_id: int = Field(foreign_key="user.id", index=True)
    video_file: str = Field(max_length=512)  # relative to the data dir
    original_filename: str = Field(default="", max_length=255)
    sha256: str = Field(max_length=64, index=True)
    size_bytes: int
    fps: float
    frame_count: int
    width: int
    height: int
    codec: str = Field(default="", max_length=32)
    stride: int = 1
    status: ProcedureStatus = Field(default=ProcedureStatus.ingesting)
    created_at: datetime = Field(default_factory=utcnow)
    # Deleting keeps the row and its decision log as an archive; the video and artifacts are removed.
    deleted_at: datetime | None = Field(default=None, index=True)
    deleted_by: int | None = Field(default=None, foreign_key="user.id")


class ProcedurePublic(ProcedureBase):
    id: int
    owner_id: int
    original_filename: str
    sha256: str
    size_bytes: int
    fps: float
    frame_count: int
    width: int
    height: int
    codec: str
    stride: int
    status: ProcedureStatus
    created_at: UTCDatetime


class ProceduresPublic(SQLModel):
    data: list[ProcedurePublic]
    count: int


class JobStatus(StrEnum):
    queued = "queued"
    running = "running"
    # A stage fanned out into part jobs (one per track) that any worker may take; it runs again to
    # join them once every part is done.
    waiting = "waiting"
    done = "done"
    failed = "failed"
    cancelled = "cancelled"


class Job(SQLModel, table=True):
    __table_args__ = (Index("ix_job_procedure_stage", "procedure_id", "stage"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    procedure_id: int = Field(foreign_key="procedure.id", ondelete="CASCADE")
    # A part job (one track of a fanned-out stage) names the job of its stage.
    parent_id: int | None = Field(default=None, foreign_key="job.id", index=True, ondelete="CASCADE")
    stage: str = Field(max_length=32)
    status: JobStatus = Field(default=JobStatus.queued, index=True)
    progress: float = 0.0
    message: str = Field(default="", max_length=500)
    params: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    attempts: int = 0
    max_attempts: int = 2
    # Attempts whose worker died (killed, out of memory) since a person last started the job: they do
    # not count against max_attempts, which is for the job's own errors, but against job_max_deaths.
    deaths: int = 0
    # A job re-queued after its worker died starts no earlier than this (a growing back-off).
    not_before: datetime | None = None
    cancel_requested: bool = False
    error: str | None = None
    engine_name: str | None = Field(default=None, max_length=64)
    engine_version: str | None = Field(default=None, max_length=64)
    heartbeat_at: datetime | None = None
    # Done, and the stages it asks for next may not be queued yet: set in the transaction that marks the
    # job done, cleared once they are queued and handed to the queue, so that a worker killed in between
    # leaves the sweep something to finish (an outbox).
    followups_pending: bool = Field(default=False, index=True)
    created_at: datetime = Field(default_factory=utcnow)
    started_at: datetime | None = None
    finished_at: datetime | None = None


class JobPublic(SQLModel):
    id: int
    procedure_id: int
    parent_id: int | None = None
    stage: str
    status: JobStatus
    progress: float
    message: str
    params: dict[str, Any]
    attempts: int
    max_attempts: int
    deaths: int
    not_before: UTCDatetime | None
    cancel_requested: bool
    error: str | None
    engine_name: str | None
    engine_version: str | None
    heartbeat_at: UTCDatetime | None
    created_at: UTCDatetime
    started_at: UTCDatetime | None
    finished_at: UTCDatetime | None


class JobsPublic(SQLModel):
    data: list[JobPublic]
    count: int


class RegistryFrame(SQLModel, table=True):
    """Registry index r <-> video frame r*stride <-> timestamp (from the stream's pts)."""

    __tablename__ = "registry_frame"
    __table_args__ = (UniqueConstraint("procedure_id", "video_frame"),)

    procedure_id: int = Field(foreign_key="procedure.id", primary_key=True, ondelete="CASCADE")
    registry_index: int = Field(primary_key=True)
    video_frame: int
    timestamp_s: float


class AuditEvent(SQLModel, table=True):
    __tablename__ = "audit_event"
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    at: datetime = Field(default_factory=utcnow, index=True)
    user_id: int | None = Field(default=None, foreign_key="user.id")
    action: str = Field(max_length=64)
    target_type: str = Field(default="", max_length=32)
    target_id: int | None = None
    detail: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))


class UserSession(SQLModel, table=True):
    """A login, revocable server-side: the signed cookie names it, and logout or a password change ends it."""

    __tablename__ = "user_session"

    token_hash: str = Field(primary_key=True, max_length=64)  # sha256 of the cookie's token
    user_id: int = Field(foreign_key="user.id", index=True, ondelete="CASCADE")
    created_at: datetime = Field(default_factory=utcnow)
    expires_at: datetime
    revoked_at: datetime | None = None


class LoginFailure(SQLModel, table=True):
    """Failed logins in the throttle window, per account and per client (the audit log keeps them all)."""

    __tablename__ = "login_failure"
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    at: datetime = Field(default_factory=utcnow, index=True)
    email: str = Field(max_length=255, index=True)
    client: str = Field(max_length=64, index=True)
