"""The review queue: undecided pairs between the thresholds, most uncertain first.

Uncertainty = distance of the score to the nearer threshold (smaller = more uncertain); ties go to the
pair whose decision would change more (different lesions now), then to the pair id. Each item carries
the evidence the API serves: score components, temporal gap, shared nodes, the frames of the two views
the appearance term compared (the API renders them with mask outlines)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from app.pipeline.identity.decisions import DecisionEvent, DecisionState, resolve
from app.pipeline.identity.lesions import Clustering
from app.pipeline.identity.types import IdentityParams, PairScore, pair_key


@dataclass
class QueueItem:
    pair: PairScore
    uncertainty: float
    lesion_a: int | None
    lesion_b: int | None

    @property
    def already_same_lesion(self) -> bool:
        return self.lesion_a is not None and self.lesion_a == self.lesion_b

    def to_dict(self) -> dict[str, Any]:
        p = self.pair
        return {
            **p.to_dict(),
            "uncertainty": round(float(self.uncertainty), 6),
            "lesion_a": self.lesion_a,
            "lesion_b": self.lesion_b,
            "already_same_lesion": self.already_same_lesion,
        }


def uncertainty(score: float, params: IdentityParams) -> float:
    return min(abs(score - params.merge_threshold), abs(score - params.reject_threshold))


def review_queue(pairs: Iterable[PairScore], params: IdentityParams,
                 decisions: Iterable[DecisionEvent] | DecisionState = (),
                 clustering: Clustering | None = None) -> list[QueueItem]:
    state = decisions if isinstance(decisions, DecisionState) else resolve(decisions)
    lesion_of = clustering.track_lesion if clustering else {}
    items = []
    for p in pairs:
        if p.proposal != "review" or pair_key(p.a, p.b) in state.in_force:
            continue
        items.append(QueueItem(p, uncertainty(p.score, params), lesion_of.get(p.a), lesion_of.get(p.b)))
    items.sort(key=lambda it: (round(it.uncertainty, 9), it.already_same_lesion, pair_key(it.pair.a, it.pair.b)))
    return items
