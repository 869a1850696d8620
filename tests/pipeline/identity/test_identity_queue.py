from app.pipeline.identity import DecisionEvent, IdentityParams, PairScore, cluster_tracks, review_queue


def pair(a, b, score):
    params = IdentityParams()
    from app.pipeline.identity import propose
    proposal, reason = propose(score, None, params, node=1.0)
    return PairScore(a=a, b=b, score=score, components={"appearance": score, "node": 1.0}, proposal=proposal,
                     reason=reason,
                     gap_registry=10, shared_nodes=[3])


def test_queue_holds_undecided_review_pairs_nearest_a_threshold_first():
    params = IdentityParams()
    pairs = [pair(1, 2, 0.42), pair(1, 3, 0.49), pair(2, 3, 0.36), pair(3, 4, 0.7), pair(4, 5, 0.1),
             pair(5, 6, 0.45)]
    q = review_queue(pairs, params, [DecisionEvent(5, 6, "reject", "dr", "t")])
    assert [(it.pair.a, it.pair.b) for it in q] == [(1, 3), (2, 3), (1, 2)]
    d = q[0].to_dict()
    assert d["components"]["appearance"] == 0.49 and d["shared_nodes"] == [3] and d["gap_registry"] == 10
    assert abs(d["uncertainty"] - 0.01) < 1e-9


def test_queue_marks_pairs_already_joined_through_other_merges():
    params = IdentityParams()
    pairs = [pair(1, 2, 0.8), pair(2, 3, 0.8), pair(1, 3, 0.4)]
    q = review_queue(pairs, params, clustering=cluster_tracks([1, 2, 3], pairs))
    assert len(q) == 1 and q[0].already_same_lesion
