"""Proposal-level consistency: an auto-merge that would join co-visible tracks goes to review."""

from app.pipeline.identity import IdentityParams, PairScore, apply_decisions, reclassify, resolve_conflicts


def pair(a, b, score, cannot=None):
    proposal = "reject" if cannot is not None else ("auto-merge" if score >= 0.5 else "review")
    return PairScore(a=a, b=b, score=score, components={}, proposal=proposal, reason="", cannot_link_frame=cannot)


def test_weaker_merge_across_a_cannot_link_is_demoted_to_review_with_the_reason():
    # 1-2 and 3-4 are strong; 2-3 would join {1, 2} and {3, 4} although 1 and 4 are co-visible.
    pairs = resolve_conflicts([pair(1, 2, 0.9), pair(3, 4, 0.8), pair(2, 3, 0.6), pair(1, 4, 0.1, cannot=42)])
    by = {(p.a, p.b): p for p in pairs}
    assert by[(1, 2)].proposal == by[(3, 4)].proposal == "auto-merge"
    assert by[(2, 3)].proposal == "review"
    assert "would join tracks 1 and 4 (co-visible in frame 42)" in by[(2, 3)].reason
    clustering, queue = apply_decisions([1, 2, 3, 4], pairs, IdentityParams())
    assert not clustering.blocked  # nothing left for the clustering to refuse
    assert [(it.pair.a, it.pair.b) for it in queue] == [(2, 3)]


def test_consistent_merges_are_left_alone_and_reclassify_applies_the_rule():
    pairs = [pair(1, 2, 0.9), pair(2, 3, 0.7), pair(1, 3, 0.3, cannot=5), pair(3, 4, 0.6)]
    out = reclassify(pairs, IdentityParams(merge_threshold=0.5, reject_threshold=0.35))
    by = {(p.a, p.b): p.proposal for p in out}
    # 1-2 first; 2-3 would put 3 with 1 -> review; 3-4 joins only {3} and {4} -> stays a merge.
    assert by == {(1, 2): "auto-merge", (2, 3): "review", (1, 3): "reject", (3, 4): "auto-merge"}
    # At a threshold above 0.7 only 1-2 merges and nothing conflicts.
    high = {(p.a, p.b): p.proposal for p in reclassify(pairs, IdentityParams(merge_threshold=0.8))}
    assert high[(2, 3)] == "review" and high[(1, 2)] == "auto-merge"
