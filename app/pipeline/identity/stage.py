"""Layer 4 in one call: candidate pairs -> scores -> proposals -> lesions (+ decisions) -> review queue."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from app.engines.base import Described, describe_engine
from app.pipeline.identity.appearance import AppearanceIndex, Verifier
from app.pipeline.identity.candidates import candidate_pairs
from app.pipeline.identity.decisions import DecisionEvent, resolve
from app.pipeline.identity.lesions import Clustering, cluster_tracks
from app.pipeline.identity.queue import QueueItem, review_queue
from app.pipeline.identity.score import resolve_conflicts, score_pair
from app.pipeline.identity.types import IdentityParams, PairScore, TrackInput


@dataclass
class IdentityResult:
    params: IdentityParams
    pairs: list[PairScore]
    clustering: Clustering
    queue: list[QueueItem]
    engine: dict[str, Any]

    @property
    def lesions(self):
        return self.clustering.lesions

    def to_dict(self) -> dict[str, Any]:
        return {
            "params": self.params.to_dict(),
            "engine": dict(self.engine),
            "pairs": [p.to_dict() for p in self.pairs],
            "lesions": [les.to_dict() for les in self.clustering.lesions],
            "blocked": list(self.clustering.blocked),
            "queue": [it.to_dict() for it in self.queue],
        }


def score_tracks(tracks: list[TrackInput], embedder: Any, params: IdentityParams,
                 verifier: Verifier | None = None, stride: int = 1,
                 fps: float | None = None) -> list[PairScore]:
    """Every candidate pair, scored and proposed (the expensive part; decisions do not change it)."""
    by_id = {t.track_id: t for t in tracks}
    index = AppearanceIndex.build(tracks, embedder, verifier)
    return resolve_conflicts([score_pair(c, by_id[c.a], by_id[c.b], index, params, verifier, fps)
                              for c in candidate_pairs(tracks, stride, params.same_object_iou)], params)


def apply_decisions(track_ids: Iterable[int], pairs: list[PairScore], params: IdentityParams,
                    decisions: Iterable[DecisionEvent] = ()) -> tuple[Clustering, list[QueueItem]]:
    """The merge decision: which tracks are one lesion, from the pairs' proposals plus the decision log,
    and what the physician is asked next. The one place a proposal becomes a merge, for the identity
    stage, `lesionmap analyze`, every read of a procedure's state (API, record; from stored scores)
    and the threshold grid of the evaluation. Cheap: run on every decision."""
    state = resolve(decisions)
    clustering = cluster_tracks(track_ids, pairs, state)
    return clustering, review_queue(pairs, params, state, clustering)


def run_identity(tracks: list[TrackInput], embedder: Any, params: IdentityParams,
                 verifier: Verifier | None = None, decisions: Iterable[DecisionEvent] = (),
                 stride: int = 1, fps: float | None = None) -> IdentityResult:
    pairs = score_tracks(tracks, embedder, params, verifier, stride, fps)
    clustering, queue = apply_decisions([t.track_id for t in tracks], pairs, params, decisions)
    engine = describe_engine(embedder)
    if verifier is not None and verifier is not embedder:
        engine["verifier"] = verifier.info() if isinstance(verifier, Described) else type(verifier).__name__
    return IdentityResult(params, pairs, clustering, queue, engine)
