"""Sighting proposals as the physician handles them: listed beside their track, accepted (a new prompt,
tracked at once, marked as proposed by the system and accepted by the named physician) or dismissed
(kept, so that the search never proposes that place again). Both decisions are audited; neither is
undone by a re-run of the search, which replaces only undecided proposals."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlmodel import Session, col, delete, select, update

from app.core.fields import utc_iso
from app.models import (
    AuditEvent,
    Job,
    LesionPrompt,
    ProposalPublic,
    SightingProposal,
    Track,
    TrackFrameRow,
    User,
    utcnow,
)
from app.pipeline.proposals import Proposal, ProposalParams
from app.values import box_iou


class ProposalConflict(ValueError):
    """A decision the proposal's state refuses (a dismissed one accepted, an accepted one dismissed)."""


def public(session: Session, rows: Sequence[SightingProposal]) -> list[ProposalPublic]:
    users = {u.id: u.email for u in session.exec(
        select(User).where(col(User.id).in_({r.decided_by for r in rows if r.decided_by}))).all()}
    return [ProposalPublic.model_validate(r, update={"box": [r.x0, r.y0, r.x1, r.y1],
                                                     "decided_by": users.get(r.decided_by)}) for r in rows]


def _seen_already(session: Session, procedure_id: int, rows: Sequence[SightingProposal]) -> set[int]:
    """Pending proposals a track now holds (one accepted beside them, or a box drawn there, was tracked
    since the search ran): nothing is left to decide about them."""
    frames = {r.frame for r in rows if r.status == "pending"}
    if not frames:
        return set()
    tracked: dict[int, list[tuple[float, float, float, float]]] = {}
    for f in session.exec(select(TrackFrameRow).join(Track, col(Track.id) == col(TrackFrameRow.track_id)).where(
            Track.procedure_id == procedure_id, col(TrackFrameRow.frame).in_(frames),
            col(TrackFrameRow.outside).is_(False))).all():
        tracked.setdefault(f.frame, []).append((f.x0, f.y0, f.x1, f.y1))
    return {r.id for r in rows if r.status == "pending" and any(
        box_iou((r.x0, r.y0, r.x1, r.y1), b) >= ProposalParams.covered_iou for b in tracked.get(r.frame, ()))}


def listed(session: Session, procedure_id: int, status: str | None = None) -> list[ProposalPublic]:
    """The proposals, per source prompt by rank; pending ones that a track holds by now are left out."""
    query = select(SightingProposal).where(SightingProposal.procedure_id == procedure_id)
    if status is not None:
        query = query.where(SightingProposal.status == status)
    rows = session.exec(query.order_by(SightingProposal.source_prompt_id, SightingProposal.rank,
                                       SightingProposal.id)).all()
    seen = _seen_already(session, procedure_id, rows)
    return public(session, [r for r in rows if r.id not in seen])


def _source_prompt(session: Session, track_id: int) -> int | None:
    track = session.get(Track, track_id)
    return None if track is None else track.prompt_id


def dismissed_frames(session: Session, track_id: int) -> list[int]:
    """Video frames of the proposals dismissed for the lesion of this track's prompt."""
    source = _source_prompt(session, track_id)
    if source is None:
        return []
    return list(session.exec(select(SightingProposal.frame).where(
        SightingProposal.source_prompt_id == source, SightingProposal.status == "dismissed")).all())


def save(session: Session, procedure_id: int, track_id: int, proposals: Sequence[Proposal], engine: dict[str, Any],
         job_id: int | None) -> None:
    """The search's proposals for one track, replacing its prompt's undecided ones."""
    source = _source_prompt(session, track_id)
    if source is None:
        return  # a track without a prompt (imported) has no one to propose to
    session.exec(delete(SightingProposal).where(SightingProposal.source_prompt_id == source,
                                                SightingProposal.status == "pending"))
    session.add_all(SightingProposal(
        procedure_id=procedure_id, source_prompt_id=source, track_id=track_id, frame=p.frame,
        x0=p.box[0], y0=p.box[1], x1=p.box[2], y1=p.box[3], score=p.score, components=p.to_dict()["components"],
        node=p.node, rank=rank, engine=engine, job_id=job_id) for rank, p in enumerate(proposals, 1))


@dataclass(frozen=True)
class Accepted:
    proposal: SightingProposal
    prompt: LesionPrompt
    job: Job | None  # the tracking run of the new prompt (None: accepted before, already asked for)


def _decide(session: Session, row: SightingProposal, status: str, user: User, **values: Any) -> bool:
    """Moves a pending proposal to `status` in one conditional write, so that of two concurrent
    decisions exactly one takes effect. False: it was decided already."""
    done = session.exec(update(SightingProposal).where(
        col(SightingProposal.id) == row.id, col(SightingProposal.status) == "pending").values(
        status=status, decided_by=user.id, decided_at=utcnow(), **values))
    return bool(done.rowcount)


def accept(session: Session, row: SightingProposal, user: User) -> Accepted:
    if row.status == "accepted":
        return Accepted(row, session.get(LesionPrompt, row.prompt_id), None)
    if row.status == "dismissed":
        raise ProposalConflict(f"proposal {row.id} was dismissed; it cannot be accepted")
    source = session.get(LesionPrompt, row.source_prompt_id)
    prompt = LesionPrompt(procedure_id=row.procedure_id, frame=row.frame, x0=row.x0, y0=row.y0, x1=row.x1,
                          y1=row.y1, label=None if source is None else source.label, source="proposal",
                          created_by=user.id)
    session.add(prompt)
    session.flush()
    if not _decide(session, row, "accepted", user, prompt_id=prompt.id):
        session.rollback()
        session.refresh(row)
        return accept(session, row, user)
    session.add(AuditEvent(user_id=user.id, action="proposal_accept", target_type="proposal", target_id=row.id,
                           detail={"prompt_id": prompt.id, "frame": row.frame, "score": row.score,
                                   "source_prompt_id": row.source_prompt_id}))
    session.commit()
    session.refresh(row)
    session.refresh(prompt)
    from app.workers import runner  # the runner's stages write through the store, which reads this module

    job = runner.enqueue(session, row.procedure_id, "tracking", {"prompt_ids": [prompt.id]})
    return Accepted(row, prompt, job)


def dismiss(session: Session, row: SightingProposal, user: User) -> SightingProposal:
    if row.status == "dismissed":
        return row
    if row.status == "accepted":
        raise ProposalConflict(f"proposal {row.id} was accepted (prompt {row.prompt_id}); delete that prompt instead")
    if not _decide(session, row, "dismissed", user):
        session.rollback()
        session.refresh(row)
        return dismiss(session, row, user)
    session.add(AuditEvent(user_id=user.id, action="proposal_dismiss", target_type="proposal", target_id=row.id,
                           detail={"frame": row.frame, "box": [row.x0, row.y0, row.x1, row.y1], "score": row.score,
                                   "source_prompt_id": row.source_prompt_id}))
    session.commit()
    session.refresh(row)
    return row


def accepted_by_prompt(session: Session, procedure_id: int) -> dict[int, dict[str, Any]]:
    """What the record says of a prompt an accepted proposal made: who accepted it, when, its score."""
    rows = session.exec(select(SightingProposal).where(SightingProposal.procedure_id == procedure_id,
                                                       SightingProposal.status == "accepted")).all()
    users = {u.id: u.email for u in session.exec(
        select(User).where(col(User.id).in_({r.decided_by for r in rows}))).all()}
    return {r.prompt_id: {"proposal_id": r.id, "accepted_by": users.get(r.decided_by),
                          "accepted_at": utc_iso(r.decided_at) if r.decided_at else None,
                          "score": r.score, "components": r.components, "source_prompt_id": r.source_prompt_id}
            for r in rows if r.prompt_id is not None}
