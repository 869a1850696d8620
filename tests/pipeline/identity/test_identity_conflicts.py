"""Proposal-level consistency: an auto-merge that would join co-visible tracks, or whose pairing with
look-alike co-visible neighbours is ambiguous, goes to review."""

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


def test_look_alike_neighbours_seen_again_with_no_clear_pairing_all_go_to_review():
    # 1, 2 co-visible (insertion), 3, 4 co-visible (withdrawal); every cross pairing scores alike.
    def swap():
        return [pair(1, 3, 0.674), pair(2, 4, 0.691), pair(2, 3, 0.702), pair(1, 4, 0.657),
                pair(1, 2, 0.9, cannot=0), pair(3, 4, 0.8, cannot=1109)]

    pairs = resolve_conflicts(swap())
    by = {(p.a, p.b): p for p in pairs}
    assert all(by[k].proposal == "review" for k in [(1, 3), (2, 4), (2, 3), (1, 4)])
    assert by[(2, 3)].reason.startswith("ambiguous") and "nearly as well (0.691)" in by[(2, 3)].reason
    # With a clear pairing (margin above `ambiguity_margin`) the better one merges, the rival is beaten.
    clear = resolve_conflicts([pair(1, 3, 0.774), pair(2, 4, 0.773), pair(2, 3, 0.699), pair(1, 4, 0.658),
                               pair(1, 2, 0.9, cannot=0), pair(3, 4, 0.8, cannot=1109)])
    by = {(p.a, p.b): p for p in clear}
    assert by[(1, 3)].proposal == by[(2, 4)].proposal == "auto-merge"
    assert by[(2, 3)].proposal == by[(1, 4)].proposal == "review" and by[(2, 3)].reason.startswith("beaten")
    # Without the margin the highest of the near-equal pairings (here the wrong one, 2-3) merged.
    assert resolve_conflicts(swap(), IdentityParams(ambiguity_margin=0.0))[2].proposal == "auto-merge"


def test_a_rival_beaten_elsewhere_does_not_make_a_pairing_ambiguous():
    # 4, 5 co-visible; 6, 7 co-visible. 5-7 is close to 4-7 but loses clearly to 5-6.
    pairs = resolve_conflicts([pair(5, 6, 0.801), pair(4, 7, 0.762), pair(5, 7, 0.743),
                               pair(4, 5, 0.9, cannot=300), pair(6, 7, 0.8, cannot=700)])
    by = {(p.a, p.b): p for p in pairs}
    assert by[(5, 6)].proposal == by[(4, 7)].proposal == "auto-merge"
    assert by[(5, 7)].proposal == "review" and by[(5, 7)].reason.startswith("beaten")
