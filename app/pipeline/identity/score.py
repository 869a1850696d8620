"""The pair score and the proposal it makes.

score = (w_app * appearance + w_node * node + w_temp * temporal) / (sum of the weights whose component
has evidence), in [0, 1]. Proposal: auto-merge if score >= merge_threshold and Layer 1 puts the two
tracks at one place (`place_disagreement`), reject if < reject_threshold, review otherwise; a
cannot-link pair is rejected whatever its score.

Proposals are then made consistent as a set (`resolve_conflicts`): auto-merges are taken by descending
score into a union-find, and one that would put two co-visible tracks into one lesion (checked over the
two clusters it would join) is demoted to review. Otherwise the clustering would refuse it anyway, but
it would still be reported as an automatic merge, and the physician would never be asked about it."""

from __future__ import annotations

from typing import Any

from app.pipeline.identity.appearance import AppearanceIndex, Verifier, appearance_terms
from app.pipeline.identity.candidates import (
    Candidate,
    near_nodes,
    node_coassignment,
    node_sizes,
    size_ratio,
    temporal_component,
)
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


def place_disagreement(node: float | None, size: float | None, gap_registry: int | None,
                       params: IdentityParams) -> str | None:
    """Why Layer 1's evidence does not put the two tracks at one place (None when it does).

    Place agreement: the node component is at least node_merge_min and, at a node both were seen
    from, they look alike in size (size ratio <= size_ratio_max; None = no shared node or no boxes,
    not checked). Where Layer 1 placed either track nowhere, only a track lost and restarted
    (gap <= fragment_gap; None = unknown) counts as one place."""
    if node is None:
        if gap_registry is not None and gap_registry <= params.fragment_gap:
            return None
        gap = "unknown" if gap_registry is None else f"{gap_registry} registry frames"
        return f"Layer 1 placed one of them nowhere and the gap ({gap}) exceeds {params.fragment_gap}"
    if node < params.node_merge_min:
        return f"Layer 1 places them apart (node {node:.3f} < {params.node_merge_min})"
    if size is not None and size > params.size_ratio_max:
        return f"from the same node one looks {size:.1f}x the size of the other (> {params.size_ratio_max})"
    return None


def propose(score: float, cannot_link_frame: int | None, params: IdentityParams,
            node: float | None = None, gap_registry: int | None = None,
            size: float | None = None, appearance: float | None = None) -> tuple[str, str]:
    """Auto-merge needs the score AND place agreement (`place_disagreement`): appearance alone cannot
    auto-merge, because lesions of one colour and type look alike and a wrong merge costs more than a
    pair sent to review. Nor can place and time alone: a pair whose appearance is 0 (no view pair
    above the colour ramp's floor, no feature match) is reviewed whatever its node and temporal terms
    (app.synth seed 41 at the fast speed: two lesions of raw colour similarity 0.41, 57 frames apart at
    one node, scored 0.353)."""
    if cannot_link_frame is not None:
        return "reject", f"cannot-link: co-visible in frame {cannot_link_frame}"
    if score >= params.merge_threshold:
        if appearance is not None and appearance <= 0:
            return "review", (f"score {score:.3f} >= merge threshold {params.merge_threshold}, but the two do "
                              "not look alike (appearance 0): place and time alone do not auto-merge")
        apart = place_disagreement(node, size, gap_registry, params)
        if apart is not None:
            return "review", f"score {score:.3f} >= merge threshold {params.merge_threshold}, but {apart}"
        return "auto-merge", f"score {score:.3f} >= merge threshold {params.merge_threshold}"
    if score < params.reject_threshold:
        return "reject", f"score {score:.3f} < reject threshold {params.reject_threshold}"
    return "review", (f"score {score:.3f} between reject {params.reject_threshold} "
                      f"and merge {params.merge_threshold}")


def resolve_conflicts(pairs: list[PairScore], params: IdentityParams | None = None) -> list[PairScore]:
    """Demote (in place) auto-merge proposals that are ambiguous or would join cannot-linked tracks;
    returns `pairs`. Greedy in descending score (ties by pair), as the clustering joins them.

    Rivals of a-b: the pairings of b with a's co-visible neighbours and of a with b's. Two look-alike
    lesions seen side by side are at one place, so neither the node component nor the size cue can
    say which of them b is. A rival that outscores a-b by more than `ambiguity_margin` beats it; one
    within the margin makes both ambiguous (app.synth seed 7, degraded rendering: two hyperaemic
    pedunculated polyps 20 mm apart, the wrong pairing 0.702 / 0.657 against the right 0.674 / 0.691).
    A beaten pairing, or one refused by a conflict, is no rival to others any more.
    Conflict: a merge that would put two co-visible tracks into one lesion, checked over the two
    clusters it joins; the weaker of two mutually inconsistent merges is the one sent to review."""
    margin = (params or IdentityParams()).ambiguity_margin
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
    merges = {pair_key(p.a, p.b): p for p in pairs if p.proposal == "auto-merge"}
    dead: set[tuple[int, int]] = set()

    def rivals_of(p: PairScore) -> list[tuple[int, int, PairScore]]:
        return [(x, c, q) for x, y in ((p.a, p.b), (p.b, p.a)) for c in sorted(against[x])
                if (q := merges.get(pair_key(c, y))) is not None]

    def is_beaten(q: PairScore) -> bool:
        # Any rival that beats q scores above every pair q could tie with, so it was decided before.
        return any(r.score > q.score + margin and pair_key(r.a, r.b) not in dead for _, _, r in rivals_of(q))

    for p in sorted(merges.values(), key=lambda p: (-p.score, pair_key(p.a, p.b))):
        rivals = [(x, c, q) for x, c, q in rivals_of(p)
                  if q.score >= p.score - margin and pair_key(q.a, q.b) not in dead and not is_beaten(q)]
        if rivals:
            x, c, q = max(rivals, key=lambda r: r[2].score)
            beaten = q.score > p.score + margin
            if beaten:
                dead.add(pair_key(p.a, p.b))
            p.proposal = "review"
            p.reason = (f"{'beaten' if beaten else 'ambiguous'}: score {p.score:.3f} >= merge threshold, but "
                        f"track {q.b if q.a == c else q.a} matches {c}, co-visible with {x}, "
                        f"{'better' if beaten else 'nearly as well'} ({q.score:.3f})")
            continue
        ra, rb = find(p.a), find(p.b)
        if ra == rb:
            continue
        small, large = sorted((members[ra], members[rb]), key=len)
        hit = next(((x, min(against[x] & large)) for x in sorted(small) if against[x] & large), None)
        if hit is not None:
            x, y = pair_key(*hit)
            dead.add(pair_key(p.a, p.b))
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
        node = node_coassignment(near_nodes(ta, params.near_share), near_nodes(tb, params.near_share),
                                 params.node_hops, params.node_support_share)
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
        "size_ratio": size_ratio(node_sizes(ta), node_sizes(tb)),
    }
    score = combine(components, params)
    proposal, reason = propose(score, cand.cannot_link_frame, params, node, cand.gap_registry,
                               components["size_ratio"], components["appearance"])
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
        proposal, reason = propose(p.score, p.cannot_link_frame, params, p.components.get("node"),
                                   p.gap_registry, p.components.get("size_ratio"), p.components.get("appearance"))
        out.append(PairScore(**{**p.__dict__, "proposal": proposal, "reason": reason}))
    return resolve_conflicts(out, params)
