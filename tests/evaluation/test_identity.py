import pytest

from app.evaluation.identity import evaluate_identity, format_table, grid_row, plot_identity
from app.pipeline.identity import PairScore


def pair(a, b, score, cannot=None):
    return PairScore(a=a, b=b, score=score, components={"appearance": score, "node": None, "temporal": 0.5},
                     proposal="?", reason="", cannot_link_frame=cannot)


# GT: tracks 1,2,3 are lesion A; 4,5 lesion B; 6 lesion C.
GT = {1: "A", 2: "A", 3: "A", 4: "B", 5: "B", 6: "C"}
PAIRS = [pair(1, 2, 0.8), pair(2, 3, 0.55), pair(1, 3, 0.3), pair(4, 5, 0.47), pair(3, 4, 0.46),
         pair(1, 4, 0.2), pair(5, 6, 0.9, cannot=77), pair(2, 6, 0.36)]


def test_grid_row_counts_purity_recall_and_mixing():
    r = grid_row(PAIRS, GT, threshold=0.5, reject=0.35)
    assert (r.merged, r.queue, r.rejected) == (2, 3, 3)  # the 0.9 cannot-link pair is a reject
    assert r.purity == 1.0 and r.same_pairs == 4
    assert r.recall == pytest.approx(2 / 4)
    assert r.cluster_recall == pytest.approx(3 / 4)  # 1-3 joins transitively through 2
    assert r.gt_mixed_clusters == 0
    low = grid_row(PAIRS, GT, threshold=0.45, reject=0.35)
    assert low.merged == 4 and low.purity == pytest.approx(3 / 4)
    assert low.gt_mixed_clusters == 1  # A and B joined through 3-4
    assert low.clusters_per_lesion == {"A": 1, "B": 1, "C": 1}


def test_sweep_finds_the_best_recall_at_full_purity(tmp_path):
    ev = evaluate_identity(PAIRS, GT)
    assert [r.threshold for r in ev.table] == [0.75, 0.5, 0.45, 0.4]
    assert ev.best_pure.threshold == pytest.approx(0.47)
    assert ev.best_pure.recall == pytest.approx(3 / 4)
    assert ev.distributions["score"]["same"]["n"] == 4
    assert ev.distributions["node"]["same"]["n"] == 0
    assert "0.50" in format_table(ev.table)
    png = plot_identity(ev, tmp_path / "identity.png")
    assert png.stat().st_size > 1000
