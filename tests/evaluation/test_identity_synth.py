"""End to end on a tiny synthetic procedure: GT-derived tracks, real classical embedder, Layer 1 nodes."""

import pytest

from app.evaluation.identity_synth import evaluate_synth


@pytest.mark.slow
def test_gt_derived_tracks_score_and_evaluate(tmp_path):
    res = evaluate_synth(tmp_path, frames=160, lesions=3, seed=5, width=160, use_topology=True, clean=True)
    ev = res["evaluation"]
    assert res["tracks"] >= 3 and ev.pairs == res["tracks"] * (res["tracks"] - 1) // 2
    assert [r.threshold for r in ev.table] == [0.75, 0.5, 0.45, 0.4]
    for p in res["pairs"]:
        assert 0.0 <= p.score <= 1.0
        if p.cannot_link_frame is not None:
            assert res["gt"][p.a] != res["gt"][p.b]  # co-visible GT observations are different lesions
    assert res["topology"]["stride"] == 1
