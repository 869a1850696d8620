"""Patients: pseudonymous groups of procedures, and what linking two of their procedures produced.

A patient is known only by the keyed hash of the key the physician gave (app/services/patients.py):
the hospital's identifier is never stored, put in a URL or logged."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column, UniqueConstraint
from sqlmodel import Field, SQLModel

from app.models.core import NEVER_REUSE_IDS, utcnow


class Patient(SQLModel, table=True):
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    # HMAC-SHA256 of the normalised key with the server's patient-key secret, hex
    key_hash: str = Field(max_length=64, unique=True, index=True)
    created_by: int = Field(foreign_key="user.id")
    created_at: datetime = Field(default_factory=utcnow)


class PatientProcedure(SQLModel, table=True):
    """A procedure belongs to at most one patient."""
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    patient_id: int = Field(foreign_key="patient.id", index=True, ondelete="CASCADE")
    procedure_id: int = Field(foreign_key="procedure.id", unique=True, ondelete="CASCADE")
    linked_by: int = Field(foreign_key="user.id")
    linked_at: datetime = Field(default_factory=utcnow)


class CrossLink(SQLModel, table=True):
    """The link of a later procedure to an earlier one (app/pipeline/cross_exam.py's result)."""
    __table_args__ = (UniqueConstraint("earlier_id", "later_id"), NEVER_REUSE_IDS)

    id: int | None = Field(default=None, primary_key=True)
    earlier_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    later_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    result: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    job_id: int | None = Field(default=None)
    created_at: datetime = Field(default_factory=utcnow)


class CrossDecision(SQLModel, table=True):
    """A physician's decision on a cross-procedure lesion pair; append-only, as Layer 4's."""
    __table_args__ = NEVER_REUSE_IDS

    id: int | None = Field(default=None, primary_key=True)
    earlier_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    later_id: int = Field(foreign_key="procedure.id", index=True, ondelete="CASCADE")
    a: int                      # lesion id in the earlier procedure
    b: int                      # lesion id in the later one
    action: str = Field(max_length=16)
    user_id: int = Field(foreign_key="user.id")
    note: str = Field(default="", max_length=500)
    created_at: datetime = Field(default_factory=utcnow)
