from app.pipeline.identity import DecisionEvent, PairScore, cluster_tracks


def pair(a, b, score, proposal="auto-merge", cannot=None):
    return PairScore(a=a, b=b, score=score, components={}, proposal="reject" if cannot is not None else proposal,
                     reason="", cannot_link_frame=cannot)


def ev(a, b, action, user="dr.a", time="2026-12-13T17:00:00Z"):
    return DecisionEvent(a=a, b=b, action=action, user=user, time=time)


def groups(clustering):
    return sorted(tuple(les.tracks) for les in clustering.lesions)


def test_auto_merges_chain_into_one_lesion_with_the_smallest_track_as_id():
    c = cluster_tracks([3, 7, 9], [pair(7, 9, 0.8), pair(3, 9, 0.6)])
    assert groups(c) == [(3, 7, 9)]
    assert c.lesions[0].lesion_id == 3
    assert c.track_lesion == {3: 3, 7: 3, 9: 3}


def test_cannot_link_blocks_a_transitive_join_checked_over_the_whole_cluster():
    # 1-2 and 2-3 would merge, but 1 and 3 are co-visible: the weaker edge (2-3) is refused.
    pairs = [pair(1, 2, 0.9), pair(2, 3, 0.7), pair(1, 3, 0.2, cannot=120)]
    c = cluster_tracks([1, 2, 3], pairs)
    assert groups(c) == [(1, 2), (3,)]
    (b,) = c.blocked
    assert (b["a"], b["b"]) == (2, 3)
    assert "cannot-link: co-visible in frame 120" in b["reason"]


def test_physician_rejection_blocks_an_auto_merge_and_a_transitive_one():
    pairs = [pair(1, 2, 0.9), pair(2, 3, 0.8), pair(3, 4, 0.7)]
    direct = cluster_tracks([1, 2, 3, 4], pairs, [ev(2, 3, "reject")])
    assert groups(direct) == [(1, 2), (3, 4)]
    transitive = cluster_tracks([1, 2, 3, 4], pairs, [ev(1, 4, "reject")])
    # 1-2, 2-3 join; 3-4 would put 4 with 1 across the rejection.
    assert groups(transitive) == [(1, 2, 3), (4,)]
    assert "physician rejection" in transitive.blocked[0]["reason"]


def test_physician_confirmation_joins_review_pairs_but_never_a_cannot_link():
    pairs = [pair(1, 2, 0.4, proposal="review"), pair(2, 3, 0.1, cannot=5)]
    c = cluster_tracks([1, 2, 3], pairs, [ev(1, 2, "confirm"), ev(2, 3, "confirm")])
    assert groups(c) == [(1, 2), (3,)]
    assert c.blocked[0]["source"] == "physician"
    assert c.lesions[0].edges[0]["source"] == "physician"


def test_undo_reverts_the_pairs_latest_decision_only():
    pairs = [pair(1, 2, 0.9), pair(3, 4, 0.4, proposal="review")]
    log = [ev(1, 2, "reject"), ev(3, 4, "confirm")]
    assert groups(cluster_tracks([1, 2, 3, 4], pairs, log)) == [(1,), (2,), (3, 4)]
    log.append(ev(1, 2, "undo"))  # the rejection goes; the auto-merge is back in force
    assert groups(cluster_tracks([1, 2, 3, 4], pairs, log)) == [(1, 2), (3, 4)]
    log += [ev(3, 4, "reject"), ev(3, 4, "undo")]  # reject replaced the confirm, undo brings it back
    assert groups(cluster_tracks([1, 2, 3, 4], pairs, log)) == [(1, 2), (3, 4)]
    log.append(ev(3, 4, "undo"))
    assert groups(cluster_tracks([1, 2, 3, 4], pairs, log)) == [(1, 2), (3,), (4,)]


def test_ids_are_stable_under_rerun_input_order_and_unrelated_decisions():
    pairs = [pair(4, 8, 0.9), pair(8, 11, 0.7), pair(2, 6, 0.6)]
    first = cluster_tracks([2, 4, 6, 8, 11], pairs)
    again = cluster_tracks([11, 8, 6, 4, 2], list(reversed(pairs)))
    assert first.track_lesion == again.track_lesion
    after = cluster_tracks([2, 4, 6, 8, 11], pairs, [ev(2, 6, "reject")])
    assert after.track_lesion[8] == first.track_lesion[8] == 4  # the untouched lesion keeps its id
    assert after.track_lesion[6] == 6 and after.track_lesion[2] == 2


def test_split_off_part_takes_its_own_smallest_track():
    pairs = [pair(1, 5, 0.9), pair(5, 7, 0.8)]
    c = cluster_tracks([1, 5, 7], pairs, [ev(1, 5, "reject")])
    assert c.track_lesion == {1: 1, 5: 5, 7: 5}
