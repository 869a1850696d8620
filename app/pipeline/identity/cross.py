"""Lesion identity across two examinations of one patient: which lesion of the later procedure (B)
is which lesion of the earlier one (A).

The units are each procedure's lesions as its own identity stage and its physician left them: a
lesion's tracks are joined into one input (`lesion_input`), so the decisions made within a procedure
are taken as they stand and never changed here. A pair (A lesion, B lesion) is scored with Layer 4's
terms:
- appearance: `appearance_terms` over the two lesions' views (the best view pair, feature matches);
- place: Layer 4's node co-assignment, with the B lesion's frames placed on A's map by the
  cross-procedure localization (app/pipeline/topology/cross.py) and the A lesion's by A's own Layer 1;
- size, leniently: a lesion may have grown since, and a removed polyp leaves a scar or nothing, so size
  never rejects; only a B lesion that looks much smaller from the same place than the A lesion did
  (below 1 / size_ratio_max) or more than `growth_max` times larger is sent to review;
- no temporal term: the procedures are months apart.
The score and the proposal are Layer 4's (`combine`, `propose`), with one lenient rule added: where
the place agrees (node >= node_merge_min) a low score is reviewed, not rejected, because a new light,
preparation or growth changes the look of the same lesion. Auto-merges are one-to-one, taken by
descending score; a later one that would give an A or a B lesion a second partner is reviewed."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from app.pipeline.identity.appearance import AppearanceIndex, Verifier, appearance_terms
from app.pipeline.identity.candidates import near_nodes, node_coassignment, node_sizes
from app.pipeline.identity.decisions import DecisionEvent, resolve
from app.pipeline.identity.score import combine, propose
from app.pipeline.identity.types import IdentityParams, TrackInput, TrackView
from app.pipeline.identity.views import BORDER_LEVEL

# B lesions are indexed after A's in the shared appearance index
B_OFFSET = 1_000_000
# the grey the mucosa around a lesion is brought to before two examinations' views are compared
RELIT_GREY = 128.0


@dataclass(frozen=True)
class CrossIdentityParams:
    # the B lesion may look up to this many times larger than the A lesion did from one place (growth)
    growth_max: float = 6.0
    # hops on A's map within which a B lesion's place counts as the A lesion's (Layer 4's node_hops is
    # 1 within one procedure; the cross-procedure localization is a node coarser)
    node_hops: int = 2
    # the colour ramp's floor for views relit against their mucosa (`relit`): Layer 4's 0.96 is set for
    # one procedure's light; across examinations relit views of one lesion scored 0.84-0.93 and of
    # different lesions 0.44-0.50 (app.synth seed 19 and its second examination, seed 119)
    hist_floor: float = 0.7


@dataclass
class CrossPair:
    a: int                                  # A lesion id
    b: int                                  # B lesion id
    score: float
    components: dict[str, float | None]
    proposal: str
    reason: str
    views: tuple[int, int] | None = None    # video frames of the best-matching views (A's, B's)

    def to_dict(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "score": round(float(self.score), 6),
                "components": {k: (None if v is None else round(float(v), 6)) for k, v in self.components.items()},
                "proposal": self.proposal, "reason": self.reason,
                "views": list(self.views) if self.views else None}


@dataclass
class PatientLesion:
    """One lesion across the procedures: its member lesions per side and the joins that made it."""
    members: list[tuple[str, int]]          # ("a" | "b", lesion id)
    edges: list[dict[str, Any]] = field(default_factory=list)


def lesion_input(lesion_id: int, tracks: list[TrackInput]) -> TrackInput:
    """One procedure lesion as one input: its tracks' frames, boxes, nodes and views together."""
    order = np.argsort(np.concatenate([t.frames for t in tracks]), kind="stable")
    cat = lambda get: np.concatenate([get(t) for t in tracks])[order]  # noqa: E731
    with_nodes = all(t.nodes is not None for t in tracks)
    with_boxes = all(t.boxes is not None for t in tracks)
    return TrackInput(lesion_id, cat(lambda t: t.frames), cat(lambda t: t.outside),
                      [v for t in tracks for v in t.views],
                      cat(lambda t: t.nodes) if with_nodes else None,
                      np.concatenate([t.boxes for t in tracks])[order] if with_boxes else None)


def relit(view: TrackView) -> TrackView:
    """The view with its colours divided by the mucosa around the lesion (per channel, the crop's lit
    pixels outside the mask brought to one grey): what two examinations' light and bowel preparation
    change is mostly a gain and a tint over the whole view, which this takes out, while the lesion's
    colour against its own mucosa stays."""
    crop = view.crop.astype(np.float32)
    around = ~view.mask & (crop.max(axis=2) > BORDER_LEVEL)
    if around.sum() < 16:
        return view
    gain = RELIT_GREY / np.maximum(crop[around].mean(axis=0), 1.0)
    out = np.clip(crop * gain[None, None, :], 0, 255).astype(np.uint8)
    return replace(view, crop=out)


def growth_ratio(a: TrackInput, b: TrackInput) -> float | None:
    """B's apparent size over A's at the shared A node where the two agree best (None: no shared node)."""
    sa, sb = node_sizes(a), node_sizes(b)
    shared = sorted(set(sa) & set(sb))
    if not shared:
        return None
    ratios = [sb[n] / sa[n] for n in shared]
    return min(ratios, key=lambda r: abs(np.log(r)))


def score_cross(a: TrackInput, b: TrackInput, index: AppearanceIndex, params: IdentityParams,
                cross: CrossIdentityParams, verifier: Verifier | None = None) -> CrossPair:
    """`b`'s nodes are already on A's map; `index` holds both under a.track_id and B_OFFSET + b.track_id."""
    terms = appearance_terms(index, a.track_id, B_OFFSET + b.track_id, replace(params, hist_floor=cross.hist_floor),
                             verifier)
    node = None
    if a.nodes is not None and b.nodes is not None:
        node = node_coassignment(near_nodes(a, params.near_share), near_nodes(b, params.near_share),
                                 cross.node_hops, params.node_support_share)
    growth = growth_ratio(a, b)
    components: dict[str, float | None] = {"appearance": terms["appearance"], "node": node, "temporal": None,
                                           "hist": terms["hist"], "hist_raw": terms["hist_raw"],
                                           "match": terms["match"], "shape": terms["shape"], "growth": growth}
    score = combine(components, params)
    proposal, reason = propose(score, None, params, node, None, None, terms["appearance"])
    place_agrees = node is not None and node >= params.node_merge_min
    if proposal == "reject" and place_agrees:
        proposal, reason = "review", (f"score {score:.3f} < reject threshold {params.reject_threshold}, but both are "
                                      f"at one place on the earlier map (node {node:.3f}): a lesion may look "
                                      "different under another light, preparation or after growing")
    if proposal == "auto-merge" and growth is not None and not (
            1.0 / params.size_ratio_max <= growth <= cross.growth_max):
        proposal, reason = "review", (f"score {score:.3f} >= merge threshold, but from one place it looks {growth:.2f}x "
                                      f"the size it did (auto-merge within 1/{params.size_ratio_max:g}-"
                                      f"{cross.growth_max:g}x)")
    return CrossPair(a.track_id, b.track_id, score, components, proposal, reason, tuple(terms["views"]))


def one_to_one(pairs: list[CrossPair]) -> list[CrossPair]:
    """Demote (in place) auto-merges that would give a lesion a second partner, weaker first."""
    taken_a: dict[int, int] = {}
    taken_b: dict[int, int] = {}
    for p in sorted((p for p in pairs if p.proposal == "auto-merge"), key=lambda p: (-p.score, p.a, p.b)):
        rival = taken_a.get(p.a, taken_b.get(p.b))
        if rival is not None:
            p.proposal = "review"
            p.reason = f"score {p.score:.3f} >= merge threshold, but a stronger pair already joins one of them"
            continue
        taken_a[p.a], taken_b[p.b] = p.b, p.a
    return pairs


def cross_pairs(lesions_a: list[TrackInput], lesions_b: list[TrackInput], embedder: Any, params: IdentityParams,
                cross: CrossIdentityParams | None = None, verifier: Verifier | None = None) -> list[CrossPair]:
    """Every (A lesion, B lesion) pair, scored and proposed; B's inputs carry nodes on A's map."""
    cross = cross or CrossIdentityParams()
    both = [TrackInput(t.track_id, t.frames, t.outside, [relit(v) for v in t.views], t.nodes, t.boxes)
            for t in lesions_a]
    both += [TrackInput(B_OFFSET + t.track_id, t.frames, t.outside, [relit(v) for v in t.views], t.nodes, t.boxes)
             for t in lesions_b]
    index = AppearanceIndex.build(both, embedder, verifier)
    pairs = [score_cross(a, b, index, params, cross, verifier) for a in lesions_a for b in lesions_b]
    return one_to_one(pairs)


def patient_lesions(a_ids: list[int], b_ids: list[int], pairs: list[CrossPair],
                    decisions: list[DecisionEvent] = ()) -> tuple[list[PatientLesion], list[CrossPair]]:
    """Lesions across the two procedures: auto-merges and confirmations join, rejections and the
    one-to-one rule refuse; and the review queue (pairs proposed for review that no decision settled
    and whose lesions are both still unpaired). Decision events name pairs as (a, B_OFFSET + b)."""
    state = resolve(decisions)
    decided = {(k[0], k[1] - B_OFFSET): ev for k, ev in state.in_force.items()}
    partner_a: dict[int, tuple[int, dict[str, Any]]] = {}
    partner_b: dict[int, int] = {}
    confirmed = [(k, ev) for k, ev in decided.items() if ev.action == "confirm"]
    merges = [((p.a, p.b), p) for p in sorted(pairs, key=lambda p: (-p.score, p.a, p.b))
              if p.proposal == "auto-merge" and decided.get((p.a, p.b)) is None]
    for (a, b), why in [*[(k, {"by": "physician", "user": ev.user}) for k, ev in confirmed],
                        *[(k, {"by": "auto-merge", "score": round(p.score, 4)}) for k, p in merges]]:
        if a in partner_a or b in partner_b:
            continue
        partner_a[a] = (b, why)
        partner_b[b] = a
    out = [PatientLesion([("a", a), ("b", partner_a[a][0])], [partner_a[a][1]]) if a in partner_a
           else PatientLesion([("a", a)]) for a in a_ids]
    out += [PatientLesion([("b", b)]) for b in b_ids if b not in partner_b]
    queue = [p for p in sorted(pairs, key=lambda p: (-p.score, p.a, p.b))
             if p.proposal == "review" and (p.a, p.b) not in decided
             and p.a not in partner_a and p.b not in partner_b]
    return out, queue
