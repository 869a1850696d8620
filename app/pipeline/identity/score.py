"""The pair score and the proposal it makes.

score = (w_app * appearance + w_node * node + w_temp * temporal) / (sum of the weights whose component
has evidence). Proposal: auto-merge if score >= merge_threshold, reject if < reject_threshold, review
otherwise; a cannot-link pair is rejected whatever its score.

Proposals are then made consistent as a set (`resolve_conflicts`): auto-merges are taken by descending
score into a union-find, and one that would put two co-visible tracks into one lesion (checked over the
two clusters it would join) is demoted to review. Otherwise the clustering would refuse it anyway, but
it would still be reported as an automatic merge, and the physician would never be asked about it."""

from __future__ import annotations

from typing import Any

from app.pipeline.identity.appearance import AppearanceIndex, Verifier, appearance_terms
from app.pipeline.identity.candidates import Candidate, node_coassignment, temporal_component
from app.pipeline.identity.types import IdentityParams, PairScore, TrackInput, pair_key


def combine(components: dict[str, float | None], params: IdentityParams) -> float:
    weights = {
        "appearance": params.weight_appearance,
        "node": params.weight_node,
        "temporal": params.weight_temporal,
    }
    num = den = 0.0
    for name, w in weights.items():
        value = components.get(name)
        if value is None or w == 0:
            continue
        num += w * float(value)
        den += w
    return num / den if den > 0 else 0.0


def propose(score: float, cannot_link_frame: int | None, params: IdentityParams,
            node: float | None = None) -> tuple[str, str]:
    if cannot_link_frame is not None:
        return "reject", f"cannot-link: co-visible in frame {cannot_link_frame}"
    if score >= params.merge_threshold:
        if node is not None and node < params.node_merge_min:
            return "review", (f"score {score:.3f} >= merge threshold {params.merge_threshold}, but Layer 1 "
                              f"places them apart (node {node:.3f} < {params.node_merge_min})")
        return "auto-merge", f"score {score:.3f} >= merge threshold {params.merge_threshold}"
    if score < params.reject_threshold:
        return "reject", f"score {score:.3f} < reject threshold {params.reject_threshold}"
    return "review", (f"score {score:.3f} between reject {params.reject_threshold} "
                      f"and merge {params.merge_threshold}")


def resolve_conflicts(pairs: list[PairScore]) -> list[PairScore]:
    """Demote (in place) auto-merge proposals that would join cannot-linked tracks; returns `pairs`.

    Greedy in descending score (ties by pair), as the clustering joins them, so the weaker of two
    mutually inconsistent merges is the one sent to review."""
    against: dict[int, set[int]] = {}
    for p in pairs:
        against.setdefault(p.a, set())
        against.setdefault(p.b, set())
        if p.cannot_link_frame is not None:
            against[p.a].add(p.b)
            against[p.b].add(p.a)
    parent = {t: t for t in against}
    members = {t: {t} for t in against}

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    cannot = {pair_key(p.a, p.b): p.cannot_link_frame for p in pairs if p.cannot_link_frame is not None}
    for p in sorted((p for p in pairs if p.proposal == "auto-merge"), key=lambda p: (-p.score, pair_key(p.a, p.b))):
        ra, rb = find(p.a), find(p.b)
        if ra == rb:
            continue
        small, large = sorted((members[ra], members[rb]), key=len)
        hit = next(((x, min(against[x] & large)) for x in sorted(small) if against[x] & large), None)
        if hit is not None:
            x, y = pair_key(*hit)
            p.proposal = "review"
            p.reason = (f"conflict: score {p.score:.3f} >= merge threshold, but the merge would join tracks "
                        f"{x} and {y} (co-visible in frame {cannot[(x, y)]})")
            continue
        if len(members[ra]) < len(members[rb]):
            ra, rb = rb, ra
        parent[rb] = ra
        members[ra] |= members.pop(rb)
    return pairs


def score_pair(cand: Candidate, ta: TrackInput, tb: TrackInput, index: AppearanceIndex,
               params: IdentityParams, verifier: Verifier | None = None,
               fps: float | None = None) -> PairScore:
    terms: dict[str, Any] = appearance_terms(index, cand.a, cand.b, params, verifier)
    node = None
    if ta.nodes is not None and tb.nodes is not None:
        node = node_coassignment(ta.nodes[~ta.outside], tb.nodes[~tb.outside], params.node_hops)
    components: dict[str, float | None] = {
        "appearance": terms["appearance"],
        "node": node,
        "temporal": temporal_component(cand.gap_registry, params.temporal_scale),
        "hist": terms["hist"],
        "hist_raw": terms["hist_raw"],
        "reliability": terms["reliability"],
        "shape": terms["shape"],
        "match": terms["match"],
        "inliers": float(terms["inliers"]),
    }
    score = combine(components, params)
    proposal, reason = propose(score, cand.cannot_link_frame, params, node)
    return PairScore(
        a=cand.a,
        b=cand.b,
        score=score,
        components=components,
        proposal=proposal,
        reason=reason,
        cannot_link_frame=cand.cannot_link_frame,
        gap_registry=cand.gap_registry,
        gap_frames=cand.gap_frames,
        gap_seconds=(cand.gap_frames / fps) if fps else None,
        shared_nodes=list(cand.shared_nodes),
        views=terms["views"],
    )


def reclassify(pairs: list[PairScore], params: IdentityParams) -> list[PairScore]:
    """The same scores under other thresholds (the threshold grid re-uses the scores, never re-scores)."""
    out = []
    for p in pairs:
        proposal, reason = propose(p.score, p.cannot_link_frame, params, p.components.get("node"))
        out.append(PairScore(**{**p.__dict__, "proposal": proposal, "reason": reason}))
    return resolve_conflicts(out)
