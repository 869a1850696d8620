"""Layer 4 state from the database: stored pair scores + the decision log -> lesions and queue.

Lesions are derived here on every read (the pure `apply_decisions`), never stored. Only decisions
whose track keys still match the procedure's tracks take part; the rest are stale, kept in the log.
A physician's correction of a track (app/stages/correction.py) keeps its id and prompt and may move its
ends: a decision on it stays in force, and is shown as "track changed since decided"."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlmodel import Session, select

from app.core.config import Settings
from app.core.fields import as_utc, utc_iso
from app.models import Decision, DecisionPublic, IdentityPair, IdentityRun, Track, User
from app.pipeline.identity import (
    DecisionEvent,
    DecisionState,
    IdentityParams,
    PairScore,
    apply_decisions,
    resolve,
)
from app.pipeline.identity.lesions import Clustering
from app.pipeline.identity.queue import QueueItem


def pair_scores(session: Session, procedure_id: int) -> list[PairScore]:
    rows = session.exec(select(IdentityPair).where(IdentityPair.procedure_id == procedure_id)
                        .order_by(IdentityPair.a, IdentityPair.b)).all()
    return [PairScore(a=r.a, b=r.b, score=r.score, components=r.components, proposal=r.proposal, reason=r.reason,
                      cannot_link_frame=r.cannot_link_frame, gap_registry=r.gap_registry, gap_frames=r.gap_frames,
                      gap_seconds=r.gap_seconds, shared_nodes=list(r.shared_nodes),
                      views=tuple(r.views) if r.views else None) for r in rows]


def track_key(track: Track) -> str:
    """What a physician's decision names: the track's id, the prompt it grew from and its frame span.
    A re-run that re-tracks or re-spans the track changes the key, and the decision goes stale."""
    prompt = "-" if track.prompt_id is None else track.prompt_id
    return f"{track.id}:{prompt}:{track.first_frame}-{track.last_frame}"


def track_keys(session: Session, procedure_id: int) -> dict[int, str]:
    """Keys of the procedure's tracks that followed something (the ones identity works on)."""
    tracks = session.exec(select(Track).where(Track.procedure_id == procedure_id, Track.tracked_frames > 0)
                          .order_by(Track.id)).all()
    return {t.id: track_key(t) for t in tracks}


def corrected_times(session: Session, procedure_id: int) -> dict[int, datetime]:
    """When each corrected track of the procedure was last corrected."""
    rows = session.exec(select(Track.id, Track.corrected_at).where(
        Track.procedure_id == procedure_id, Track.corrections > 0)).all()
    return {i: as_utc(at) for i, at in rows if at is not None}


def _same_track(then: str | None, now: str | None, corrected: bool) -> bool:
    if then is None or now is None:
        return False
    # A correction keeps the id and the prompt (the key's "id:prompt" part) and may move the ends.
    return then == now or (corrected and then.rsplit(":", 1)[0] == now.rsplit(":", 1)[0])


def in_force(decision: Decision, keys: dict[int, str], corrected: dict[int, datetime] | None = None) -> bool:
    """Whether both tracks the physician decided on are still the tracks carrying those ids (as tracked
    then, or corrected since)."""
    corrected = corrected or {}
    return _same_track(decision.a_key, keys.get(decision.a), decision.a in corrected) and \
        _same_track(decision.b_key, keys.get(decision.b), decision.b in corrected)


def track_changed(decision: Decision, corrected: dict[int, datetime]) -> bool:
    """Whether one of the pair's tracks was corrected after the decision: the physician may look again."""
    return any(t in corrected and corrected[t] > as_utc(decision.at) for t in (decision.a, decision.b))


def decision_rows(session: Session, procedure_id: int) -> list[tuple[Decision, str]]:
    return list(session.exec(select(Decision, User.email).join(User, User.id == Decision.user_id)
                             .where(Decision.procedure_id == procedure_id).order_by(Decision.id)).all())


def decision_log(session: Session, procedure_id: int) -> list[DecisionPublic]:
    """The whole log, oldest first; a decision whose tracks are gone or re-run is marked stale, one whose
    track a physician corrected since is marked track_changed (it stays in force)."""
    keys, corrected = track_keys(session, procedure_id), corrected_times(session, procedure_id)
    out = []
    for d, email in decision_rows(session, procedure_id):
        live = in_force(d, keys, corrected)
        out.append(DecisionPublic.model_validate(d, update={
            "user": email, "stale": not live, "track_changed": live and track_changed(d, corrected)}))
    return out


def changed_since_decided(session: Session, procedure_id: int) -> list[DecisionPublic]:
    """The decisions in force (each pair's latest) whose tracks were corrected after them."""
    latest: dict[tuple[int, int], DecisionPublic] = {}
    for d in decision_log(session, procedure_id):
        if not d.stale:
            latest[(d.a, d.b)] = d
    return [d for d in latest.values() if d.track_changed and d.action != "undo"]


def decision_events(session: Session, procedure_id: int, keys: dict[int, str]) -> list[DecisionEvent]:
    """The decisions that shape lesions: stale ones are never re-applied to whatever holds their ids now."""
    corrected = corrected_times(session, procedure_id)
    return [DecisionEvent(a=d.a, b=d.b, action=d.action, user=email, time=utc_iso(d.at), note=d.note)
            for d, email in decision_rows(session, procedure_id) if in_force(d, keys, corrected)]


def params_of(session: Session, procedure_id: int, settings: Settings) -> IdentityParams:
    """The params the procedure's scores were made with; today's settings before it was scored."""
    run = session.exec(select(IdentityRun).where(IdentityRun.procedure_id == procedure_id)).first()
    if run is not None and run.params:
        return IdentityParams(**run.params)
    return IdentityParams.from_settings(settings)


@dataclass(frozen=True)
class IdentityState:
    """Layer 4 of a procedure as it stands now."""

    pairs: list[PairScore]  # the stored pair scores and their proposals
    clustering: Clustering  # lesions (a track without pairs is a singleton) and the refused joins
    queue: list[QueueItem]  # pairs awaiting the physician, most uncertain first
    params: IdentityParams  # what the scores were made with
    decisions: DecisionState  # the physician's decisions in force


def current(session: Session, procedure_id: int, settings: Settings) -> IdentityState:
    keys = track_keys(session, procedure_id)
    pairs = pair_scores(session, procedure_id)
    params = params_of(session, procedure_id, settings)
    events = decision_events(session, procedure_id, keys)
    clustering, queue = apply_decisions(list(keys), pairs, params, events)
    return IdentityState(pairs, clustering, queue, params, resolve(events))
