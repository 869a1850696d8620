"""Layer 4 — persistent lesion identity (pure: numpy and dataclasses in and out).

Format of its outputs: docs/identity-format.md."""

from app.pipeline.identity.candidates import (
    Candidate,
    candidate_pairs,
    combine_assignments,
    node_coassignment,
    nodes_for_frames,
)
from app.pipeline.identity.decisions import DecisionEvent, DecisionState, resolve
from app.pipeline.identity.lesions import Clustering, Lesion, cluster_tracks
from app.pipeline.identity.queue import QueueItem, review_queue
from app.pipeline.identity.score import combine, propose, reclassify, resolve_conflicts
from app.pipeline.identity.stage import IdentityResult, apply_decisions, run_identity, score_tracks
from app.pipeline.identity.types import IdentityParams, PairScore, TrackInput, TrackView, pair_key
from app.pipeline.identity.views import make_view, spread_view_frames

__all__ = [
    "Candidate", "Clustering", "DecisionEvent", "DecisionState", "IdentityParams", "IdentityResult",
    "Lesion", "PairScore", "QueueItem", "TrackInput", "TrackView", "apply_decisions", "candidate_pairs",
    "cluster_tracks", "combine", "combine_assignments", "make_view", "node_coassignment",
    "nodes_for_frames", "pair_key", "propose", "reclassify", "resolve", "resolve_conflicts", "review_queue",
    "run_identity",
    "score_tracks", "spread_view_frames",
]
