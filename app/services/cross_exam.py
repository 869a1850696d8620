"""A patient's procedures as one history: the links between consecutive examinations, the physician's
decisions on lesion pairs across them, and the patient-level record (schema lesionmap.patient/1,
app/schemas/patient.schema.json).

Each later procedure is linked to the one before it (by examination order); a lesion's history is the
chain of its cross-procedure joins (auto-merges and confirmations, one-to-one per link). Each
procedure's own lesions, and the decisions made within it, are read as they stand."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from sqlmodel import Session, func, select

from app.core.config import Settings
from app.models import AuditEvent, CrossDecision, CrossLink, Job, Procedure, User
from app.pipeline.identity import DecisionEvent
from app.pipeline.identity.cross import B_OFFSET, CrossPair, patient_lesions
from app.services.identity_state import current
from app.services.patients import patient_of, procedures_of
from app.stores.database import tracks_of
from app.workers import runner

SCHEMA_VERSION = "lesionmap.patient/1"
SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schemas" / "patient.schema.json"


@dataclass
class LinkState:
    link: CrossLink
    pairs: list[CrossPair]
    joins: list[tuple[int, int, dict[str, Any]]]    # (a, b, why) in force
    queue: list[CrossPair]
    decisions: list[dict[str, Any]]


def _pairs(doc: dict[str, Any]) -> list[CrossPair]:
    return [CrossPair(p["a"], p["b"], p["score"], p["components"], p["proposal"], p["reason"],
                      tuple(p["views"]) if p.get("views") else None) for p in doc.get("pairs", [])]


def decision_rows(session: Session, earlier_id: int, later_id: int) -> list[CrossDecision]:
    return list(session.exec(select(CrossDecision).where(CrossDecision.earlier_id == earlier_id,
                                                         CrossDecision.later_id == later_id)
                             .order_by(CrossDecision.id)).all())


def link_state(session: Session, earlier_id: int, later_id: int) -> LinkState | None:
    row = session.exec(select(CrossLink).where(CrossLink.earlier_id == earlier_id,
                                               CrossLink.later_id == later_id)).first()
    if row is None:
        return None
    pairs = _pairs(row.result)
    users = {u.id: u.email for u in session.exec(select(User)).all()}
    rows = decision_rows(session, earlier_id, later_id)
    events = [DecisionEvent(d.a, B_OFFSET + d.b, d.action, users.get(d.user_id, str(d.user_id)),
                            d.created_at.isoformat(), d.note) for d in rows]
    a_ids = sorted({p.a for p in pairs})
    b_ids = sorted({p.b for p in pairs})
    lesions, queue = patient_lesions(a_ids, b_ids, pairs, events)
    joins = [(les.members[0][1], les.members[1][1], les.edges[0]) for les in lesions if len(les.members) == 2]
    log = [{"a": d.a, "b": d.b, "action": d.action, "user": users.get(d.user_id, str(d.user_id)),
            "time": d.created_at.replace(tzinfo=d.created_at.tzinfo or UTC).isoformat(), "note": d.note}
           for d in rows]
    return LinkState(row, pairs, joins, queue, log)


def consecutive(procedures: list[Procedure]) -> list[tuple[Procedure, Procedure]]:
    return list(zip(procedures, procedures[1:], strict=False))


class LinkRefused(Exception):
    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status, self.detail = status, detail


def check_pair(session: Session, patient_id: int, earlier_id: int, later_id: int) -> None:
    """Only consecutive examinations of one patient are linked: anything else would join lesions of
    different people, or skip the examination between."""
    pairs = {(a.id, b.id) for a, b in consecutive(procedures_of(session, patient_id))}
    if (earlier_id, later_id) not in pairs:
        raise LinkRefused(422, f"procedures {earlier_id} and {later_id} are not consecutive examinations of "
                               f"patient {patient_id}")


def enqueue_link(session: Session, user: User, earlier_id: int, later_id: int, patient_id: int | None = None
                 ) -> Job:
    """Start the job that links the later procedure to the earlier one, audited. The one way a
    cross_exam job starts, whichever route asks: `patient_id` None takes the later procedure's patient."""
    if patient_id is None:
        patient_id = patient_of(session, later_id)
        if patient_id is None:
            raise LinkRefused(422, f"procedure {later_id} belongs to no patient: link both examinations to "
                                   "their patient first")
    check_pair(session, patient_id, earlier_id, later_id)
    running = session.exec(select(func.count()).select_from(Job).where(
        Job.procedure_id == later_id, Job.stage == "cross_exam", Job.status.in_(["queued", "running", "waiting"]))).one()
    if running:
        raise LinkRefused(409, "a link job of this procedure is already queued or running")
    params = {"earlier": earlier_id}
    session.add(AuditEvent(user_id=user.id, action="enqueue", target_type="procedure", target_id=later_id,
                           detail={"stage": "cross_exam", "params": params, "patient_id": patient_id}))
    job = runner.enqueue(session, later_id, "cross_exam", params)
    session.refresh(job)
    return job


def _sighting(procedure: Procedure, lesion_id: int, tracks: list[int], by_track: dict[int, dict[str, Any]]
              ) -> dict[str, Any]:
    rows = [by_track[t] for t in tracks if t in by_track]
    seen = [f for r in rows for f in r["frames"] if not f["outside"]]
    sides = [float(np.sqrt(max(f["box"][2] - f["box"][0], 0) * max(f["box"][3] - f["box"][1], 0))) for f in seen]
    best = max(range(len(sides)), key=sides.__getitem__) if sides else None
    rep = rows[0] if rows else None
    return {"procedure_id": procedure.id, "examined_at": procedure.created_at.replace(
                tzinfo=procedure.created_at.tzinfo or UTC).isoformat(),
            "lesion_id": lesion_id, "tracks": list(tracks),
            "first_frame": min((f["frame"] for f in seen), default=None),
            "last_frame": max((f["frame"] for f in seen), default=None),
            "largest_box_side_px": round(sides[best], 1) if best is not None else None,
            "representative": None if rep is None or rep["representative"] is None else {
                "track": rep["id"], "frame": rep["representative"],
                "image": f"/api/tracks/{rep['id']}/outline/{rep['representative']}.jpg"}}


def patient_record(session: Session, settings: Settings, patient_id: int) -> dict[str, Any]:
    procedures = procedures_of(session, patient_id)
    lesions_of: dict[int, dict[int, list[int]]] = {}
    tracks_by: dict[int, dict[int, dict[str, Any]]] = {}
    for p in procedures:
        state = current(session, p.id, settings)
        lesions_of[p.id] = {les.lesion_id: list(les.tracks) for les in state.clustering.lesions}
        tracks_by[p.id] = {t["id"]: t for t in tracks_of(session, p.id)[0]}
    parent: dict[tuple[int, int], tuple[int, int]] = {}

    def find(x: tuple[int, int]) -> tuple[int, int]:
        while parent.get(x, x) != x:
            x = parent[x]
        return x

    links, joined_by = [], {}
    for earlier, later in consecutive(procedures):
        state = link_state(session, earlier.id, later.id)
        if state is None:
            links.append({"earlier": earlier.id, "later": later.id, "linked": False})
            continue
        for a, b, why in state.joins:
            parent[find((later.id, b))] = find((earlier.id, a))
            joined_by[(later.id, b)] = {"earlier": earlier.id, "a": a, **why}
        corr = state.link.result.get("correspondence", {})
        links.append({"earlier": earlier.id, "later": later.id, "linked": True,
                      "linked_at": state.link.created_at.replace(tzinfo=state.link.created_at.tzinfo or UTC).isoformat(),
                      "localized_fraction": corr.get("localized_fraction"), "matches": corr.get("matches", []),
                      "pairs": [p.to_dict() for p in state.pairs], "decisions": state.decisions,
                      "queue": [[p.a, p.b] for p in state.queue]})
    groups: dict[tuple[int, int], list[tuple[int, int]]] = {}
    order = {p.id: i for i, p in enumerate(procedures)}
    for p in procedures:
        for lesion_id in sorted(lesions_of[p.id]):
            groups.setdefault(find((p.id, lesion_id)), []).append((p.id, lesion_id))
    by_id = {p.id: p for p in procedures}
    lesions = []
    for members in sorted(groups.values(), key=lambda m: (order[m[0][0]], m[0][1])):
        sightings = [{**_sighting(by_id[pid], lid, lesions_of[pid][lid], tracks_by[pid]),
                      "joined_by": joined_by.get((pid, lid))} for pid, lid in members]
        lesions.append({"patient_lesion": len(lesions) + 1, "first_seen": sightings[0]["procedure_id"],
                        "last_seen": sightings[-1]["procedure_id"], "sightings": sightings})
    return {"schema": SCHEMA_VERSION, "exported_at": datetime.now(UTC).isoformat(),
            "patient": {"id": patient_id},
            "procedures": [{"id": p.id, "name": p.name, "examined_at": p.created_at.replace(
                tzinfo=p.created_at.tzinfo or UTC).isoformat(), "frames": p.frame_count, "fps": p.fps,
                            "stride": p.stride} for p in procedures],
            "links": links, "lesions": lesions}


def validate_patient_record(record: dict[str, Any]) -> list[str]:
    """Schema problems of a patient record, as readable lines (empty = valid)."""
    import json

    import jsonschema

    validator = jsonschema.Draft202012Validator(json.loads(SCHEMA_PATH.read_text()))
    return [f"{'/'.join(str(p) for p in e.absolute_path) or '(root)'}: {e.message}"
            for e in sorted(validator.iter_errors(record), key=lambda e: list(e.absolute_path))]
