"""Patients: a pseudonymous key given by the physician groups procedures.

The key is personal data (a hospital's identifier, or one derived from it). It is normalised (outer
whitespace dropped, letters upper-cased, so 'ab 12 ' and 'AB 12' are one patient), hashed with
HMAC-SHA256 under the server's patient-key secret, and only the hash is stored. The key itself is
never stored, never put in a URL (it travels in request bodies only), never logged and never part
of an audit event or an answer: those name the patient by its row id."""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from pathlib import Path

from sqlmodel import Session, select

from app.core.config import Settings
from app.models import AuditEvent, Patient, PatientProcedure, Procedure, User

SECRET_FILE = "patient-key.secret"
KEY_MAX = 128


class PatientKeyError(ValueError):
    """A key that cannot be used; the message never quotes it."""


def secret_path(settings: Settings) -> Path:
    return Path(settings.data_dir) / SECRET_FILE


def patient_secret(settings: Settings) -> bytes:
    """LESIONMAP_PATIENT_KEY_SECRET, else this installation's own secret, made on first use."""
    if settings.patient_key_secret:
        return settings.patient_key_secret.encode()
    path = secret_path(settings)
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        # O_EXCL: two processes starting at once must not each write their own secret
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            pass
        else:
            with os.fdopen(fd, "w") as f:
                f.write(secrets.token_urlsafe(48))
    return path.read_text().strip().encode()


def describe_secret(settings: Settings) -> str:
    """Where the patient-key secret comes from, in words (printed by `serve` at start)."""
    if settings.patient_key_secret:
        return "patient keys are stored as HMAC-SHA256 with LESIONMAP_PATIENT_KEY_SECRET"
    return (f"patient keys are stored as HMAC-SHA256 with this installation's secret in {secret_path(settings)} "
            "(made on first use; set LESIONMAP_PATIENT_KEY_SECRET to choose it, and keep it: without it no "
            "stored patient can be found by its key)")


def key_hash(settings: Settings, key: str) -> str:
    if not isinstance(key, str):
        raise PatientKeyError("the patient key must be text")
    norm = " ".join(key.split()).upper()
    if not norm:
        raise PatientKeyError("the patient key is empty")
    if len(norm) > KEY_MAX:
        raise PatientKeyError(f"the patient key is longer than {KEY_MAX} characters")
    return hmac.new(patient_secret(settings), norm.encode(), hashlib.sha256).hexdigest()


def patient_of(session: Session, procedure_id: int) -> int | None:
    row = session.exec(select(PatientProcedure).where(PatientProcedure.procedure_id == procedure_id)).first()
    return row.patient_id if row else None


def procedures_of(session: Session, patient_id: int) -> list[Procedure]:
    """The patient's live procedures, oldest examination first (by upload time, then id)."""
    rows = session.exec(select(Procedure).join(PatientProcedure, PatientProcedure.procedure_id == Procedure.id)
                        .where(PatientProcedure.patient_id == patient_id, Procedure.deleted_at.is_(None))).all()
    return sorted(rows, key=lambda p: (p.created_at, p.id))


def link(session: Session, settings: Settings, procedure: Procedure, key: str, user: User) -> tuple[Patient, bool]:
    """Put the procedure under the patient of `key` (made if new); audited in the same transaction.
    Returns the patient and whether it was made. A procedure already under a patient is moved."""
    digest = key_hash(settings, key)
    patient = session.exec(select(Patient).where(Patient.key_hash == digest)).first()
    created = patient is None
    if created:
        patient = Patient(key_hash=digest, created_by=user.id)
        session.add(patient)
        session.flush()
    row = session.exec(select(PatientProcedure).where(PatientProcedure.procedure_id == procedure.id)).first()
    before = row.patient_id if row else None
    if row is None:
        session.add(PatientProcedure(patient_id=patient.id, procedure_id=procedure.id, linked_by=user.id))
    else:
        row.patient_id, row.linked_by = patient.id, user.id
        session.add(row)
    session.add(AuditEvent(user_id=user.id, action="patient_link", target_type="procedure", target_id=procedure.id,
                           detail={"patient_id": patient.id, "new_patient": created, "previous_patient_id": before}))
    session.commit()
    session.refresh(patient)
    return patient, created


def unlink(session: Session, procedure: Procedure, user: User) -> int | None:
    """Take the procedure out of its patient; returns the patient id it had (None: it had none)."""
    row = session.exec(select(PatientProcedure).where(PatientProcedure.procedure_id == procedure.id)).first()
    if row is None:
        return None
    patient_id = row.patient_id
    session.delete(row)
    session.add(AuditEvent(user_id=user.id, action="patient_unlink", target_type="procedure",
                           target_id=procedure.id, detail={"patient_id": patient_id}))
    session.commit()
    return patient_id
