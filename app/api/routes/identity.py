"""Layer 4 API: pair proposals, the review queue with evidence, lesions, and physician decisions
(confirm / reject / undo, append-only, with who and when)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, HTTPException, Query, status
from pydantic import BaseModel, Field
from sqlmodel import select

from app.api.deps import ProcedureDep, SessionDep, SettingsDep, WriterUser
from app.api.responses import errors
from app.api.schemas import DecisionResult, IdentitySummary, LesionPublic, PairPublic, QueuePublic
from app.core.fields import INT64_MAX, JsonInt, Note, Text
from app.models import AuditEvent, Decision, DecisionPublic, IdentityPair, IdentityRun
from app.pipeline.identity import pair_key
from app.services.identity_state import changed_since_decided, current, decision_log, track_keys

router = APIRouter(prefix="/api/procedures/{procedure_id}", tags=["identity"])


def _evidence(procedure_id: int, item: dict[str, Any]) -> dict[str, Any]:
    """Image URLs of the two compared views: the frame and the mask outline of each track there."""
    views = item.get("views") or [None, None]
    out = {}
    for side, track, frame in (("a", item["a"], views[0]), ("b", item["b"], views[1])):
        out[side] = None if frame is None else {
            "track": track, "frame": frame, "outline": f"/api/tracks/{track}/outline/{frame}.jpg",
            "mask": f"/api/tracks/{track}/masks/{frame}.png"}
    return out


def _keys(keys: dict[int, str], a: int, b: int) -> dict[str, str | None]:
    """The tracks' keys as shown, for the decision to send back (DecisionCreate.a_key / b_key)."""
    return {"a_key": keys.get(a), "b_key": keys.get(b)}


def _summary(session: SessionDep, procedure_id: int, settings: SettingsDep) -> dict[str, Any]:
    """What IdentitySummary describes, as the dict the decision answer extends."""
    now = current(session, procedure_id, settings)
    run = session.exec(select(IdentityRun).where(IdentityRun.procedure_id == procedure_id)).first()
    counts = {k: sum(p.proposal == k for p in now.pairs) for k in ("auto-merge", "review", "reject")}
    counts.update(pairs=len(now.pairs), queued=len(now.queue), decided=len(now.decisions.in_force),
                  lesions=len(now.clustering.lesions))
    return {
        "scored": run is not None,
        "params": now.params.to_dict(),
        "engine": run.engine if run else None,
        "counts": counts,
        "lesions": [lesion.to_dict() for lesion in now.clustering.lesions],
        "blocked": now.clustering.blocked,
    }


@router.get("/identity", response_model=IdentitySummary)
def read_identity(procedure: ProcedureDep, session: SessionDep, settings: SettingsDep) -> IdentitySummary:
    """Counts of auto-merged / queued / rejected pairs, and the lesions as they stand now."""
    return IdentitySummary.model_validate(_summary(session, procedure.id, settings))


@router.get("/lesions", response_model=list[LesionPublic])
def read_lesions(procedure: ProcedureDep, session: SessionDep, settings: SettingsDep) -> list[LesionPublic]:
    return [LesionPublic.model_validate(les) for les in _summary(session, procedure.id, settings)["lesions"]]


@router.get("/identity/pairs", response_model=list[PairPublic])
def read_pairs(procedure: ProcedureDep, session: SessionDep, settings: SettingsDep,
               proposal: Literal["auto-merge", "review", "reject"] | None = None) -> list[PairPublic]:
    now = current(session, procedure.id, settings)
    lesion_of, keys = now.clustering.track_lesion, track_keys(session, procedure.id)
    return [PairPublic.model_validate({**p.to_dict(), **_keys(keys, p.a, p.b), "lesion_a": lesion_of.get(p.a),
                                       "lesion_b": lesion_of.get(p.b), "evidence": _evidence(procedure.id, p.to_dict())})
            for p in now.pairs if proposal is None or p.proposal == proposal]


@router.get("/identity/queue", response_model=QueuePublic)
def read_queue(procedure: ProcedureDep, session: SessionDep, settings: SettingsDep,
               limit: int = Query(50, ge=1, le=1000)) -> QueuePublic:
    """Undecided review pairs, most uncertain first, each with its evidence."""
    queue, keys = current(session, procedure.id, settings).queue, track_keys(session, procedure.id)
    items = [{**it.to_dict(), **_keys(keys, it.pair.a, it.pair.b), "evidence": _evidence(procedure.id, it.to_dict())}
             for it in queue[:limit]]
    return QueuePublic.model_validate({"count": len(queue), "data": items,
                                       "changed": changed_since_decided(session, procedure.id)})


class DecisionCreate(BaseModel):
    a: JsonInt = Field(ge=1, le=INT64_MAX)
    b: JsonInt = Field(ge=1, le=INT64_MAX)
    action: Literal["confirm", "reject", "undo"]
    note: Note = ""
    # The keys of the two tracks as the physician's page showed them (GET .../identity/pairs or queue).
    # When given and the tracks have changed since, the decision is refused rather than bound to tracks
    # the physician never saw.
    a_key: Text(80) | None = None
    b_key: Text(80) | None = None


@router.post("/identity/decisions", response_model=DecisionResult, status_code=status.HTTP_201_CREATED,
             responses=errors(409))
def create_decision(procedure: ProcedureDep, body: DecisionCreate, session: SessionDep, user: WriterUser,
                    settings: SettingsDep) -> DecisionResult:
    """Append a decision on a pair of this procedure; answers with the decision and the new lesions."""
    if body.a == body.b:
        raise HTTPException(status_code=422, detail="a pair needs two different tracks")
    a, b = pair_key(body.a, body.b)
    seen = {body.a: body.a_key, body.b: body.b_key}
    keys = track_keys(session, procedure.id)
    if a not in keys or b not in keys:
        raise HTTPException(status_code=404, detail=f"tracks {a} and {b} are not tracks of this procedure")
    changed = [t for t in (a, b) if seen[t] is not None and seen[t] != keys[t]]
    if changed:
        raise HTTPException(status_code=409, detail=f"track {changed[0]} was re-tracked since the page was "
                            "loaded; reload the page and decide on what it shows now")
    pair = session.exec(select(IdentityPair).where(IdentityPair.procedure_id == procedure.id,
                                                   IdentityPair.a == a, IdentityPair.b == b)).first()
    if pair is None:
        raise HTTPException(status_code=404, detail=f"tracks {a} and {b} are not a scored pair of this procedure")
    decision = Decision(procedure_id=procedure.id, a=a, b=b, a_key=keys[a], b_key=keys[b], action=body.action,
                        user_id=user.id, note=body.note)
    session.add(decision)
    session.add(AuditEvent(user_id=user.id, action=f"identity_{body.action}", target_type="procedure",
                           target_id=procedure.id, detail={"a": keys[a], "b": keys[b], "note": body.note}))
    session.commit()
    session.refresh(decision)
    public = DecisionPublic.model_validate(decision, update={"user": user.email})
    return DecisionResult.model_validate({"decision": public, **_summary(session, procedure.id, settings)})


@router.get("/identity/decisions", response_model=list[DecisionPublic])
def read_decisions(procedure: ProcedureDep, session: SessionDep) -> list[DecisionPublic]:
    """The log, oldest first. `stale`: the tracks it named were re-run or removed, so it no longer
    shapes lesions (it is never re-applied to the tracks that hold those ids now)."""
    return decision_log(session, procedure.id)
