import json

import numpy as np
from identity_helpers import make_track

from app.engines.embedder.classical import ClassicalEmbedder
from app.pipeline.identity import DecisionEvent, IdentityParams, apply_decisions, run_identity


def tracks():
    return [
        make_track(1, 0, 40, lesion=0, nodes=3),
        make_track(2, 30, 80, lesion=1, nodes=4),  # co-visible with 1 in frames 30..39
        make_track(3, 90, 120, lesion=0, nodes=3, view_offset=5),  # lesion 0 again, short gap
        make_track(4, 2000, 2040, lesion=1, nodes=4, view_offset=7),  # lesion 1 revisited, same node
        make_track(5, 2100, 2150, lesion=2, nodes=40),
    ]


def test_stage_end_to_end_on_constructed_tracks():
    emb = ClassicalEmbedder()
    res = run_identity(tracks(), emb, IdentityParams(), verifier=emb, stride=1, fps=25.0)
    by = {(p.a, p.b): p for p in res.pairs}
    assert len(by) == 10
    assert by[(1, 2)].proposal == "reject" and by[(1, 2)].reason == "cannot-link: co-visible in frame 30"
    assert by[(1, 3)].proposal == "auto-merge"
    assert by[(2, 4)].proposal == "auto-merge"  # long gap, carried by appearance and node
    assert by[(2, 4)].components["temporal"] < 0.01 and by[(2, 4)].components["node"] == 1.0
    for p in res.pairs:
        assert 0.0 <= p.score <= 1.0
        if {p.a, p.b} in ({1, 5}, {2, 5}, {3, 5}, {4, 5}):
            assert p.proposal == "reject"
    groups = sorted(tuple(les.tracks) for les in res.lesions)
    assert groups == [(1, 3), (2, 4), (5,)]
    out = json.loads(json.dumps(res.to_dict()))
    assert set(out["pairs"][0]) >= {"a", "b", "score", "components", "proposal", "reason"}
    assert out["lesions"][0]["lesion_id"] == 1 and out["params"]["merge_threshold"] == 0.5


def test_decisions_recompute_lesions_without_rescoring():
    emb = ClassicalEmbedder()
    params = IdentityParams()
    res = run_identity(tracks(), emb, params, verifier=emb)
    log = [DecisionEvent(2, 4, "reject", "dr.b", "2026-12-13T17:40:00Z", note="different shape")]
    clustering, _ = apply_decisions([1, 2, 3, 4, 5], res.pairs, params, log)
    assert sorted(tuple(les.tracks) for les in clustering.lesions) == [(1, 3), (2,), (4,), (5,)]


def test_missing_node_evidence_renormalises_instead_of_counting_as_zero():
    emb = ClassicalEmbedder()
    t = tracks()
    for tr in t:
        tr.nodes = np.full(tr.frames.shape, -1)
    res = run_identity(t, emb, IdentityParams(), verifier=emb)
    p = next(p for p in res.pairs if (p.a, p.b) == (1, 3))
    assert p.components["node"] is None
    expected = (0.6 * p.components["appearance"] + 0.15 * p.components["temporal"]) / 0.75
    assert abs(p.score - expected) < 1e-9
