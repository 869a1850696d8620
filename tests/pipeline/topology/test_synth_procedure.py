"""Layer 1 on a real app.synth procedure (lumen, folds, roll, fast motion, re-passes), not the strip.

Localization is scored as ColonMapper scores a withdrawal against its entry map: over the withdrawal
and re-pass frames whose true place some entry-map node covers within TOLERANCE_MM of arc length
(GT 'N' frames skipped). Ground truth enters only here and in app.evaluation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.evaluation.topology import evaluate_variant
from app.pipeline.topology import ADOPTED, TopologyParams, mapping_revisits, run_topology

TOLERANCE_MM = 20.0

pytestmark = pytest.mark.slow      # rendering the procedure takes about a minute on 2 cores


def rendered_and_run(tmp_path_factory: pytest.TempPathFactory, **config):
    from app.synth import SynthConfig, generate

    # speed="fast": the old fast camera, on which these assertions were calibrated; at the
    # realistic speed these frame counts cover a colon a third to a quarter as long.
    truth = generate(SynthConfig(speed="fast", **config), Path(tmp_path_factory.mktemp("synth")))
    return truth, run_topology(truth.video_path, TopologyParams(stride=1))


@pytest.fixture(scope="module")
def procedure(tmp_path_factory: pytest.TempPathFactory):
    return rendered_and_run(tmp_path_factory, frames=400, width=192, height=168, lesions=1, seed=7)


def test_mapping_alone_yields_zero_revisits(procedure):
    _, result = procedure
    assert mapping_revisits(result.node_map) == 0
    assert result.to_json()["mapping"]["revisits"] == 0
    members = result.node_map.members[result.node_map.members >= 0]
    assert np.all(np.diff(members) >= 0)          # node ids only grow with time


def returning_scores(procedure, tolerance_mm: float):
    """The adopted variant graded on the frames after insertion (withdrawal and re-passes)."""
    truth, result = procedure
    return evaluate_variant(result.to_json(), ADOPTED, truth.arc_length, tolerance_mm, truth.phase != "insertion")


def test_entry_map_localizes_the_withdrawal_and_repasses(procedure):
    # 20 mm, the tolerance: at this fast speed (0.76 mm per frame, several times real video)
    # 10 mm is 13 frames, and since the ring spectrum's share is learnt on the procedure (0.67 here
    # instead of app.synth's fitted 0.85) and the 192-pixel video is scaled up to the working width,
    # 10 mm precision is 0.85 (20 mm 0.90 / 0.87); at the realistic speed nothing was lost
    # (benchmarks/RESULTS.md) and the independent renderer gained 0.78 -> 0.94 precision
    s = returning_scores(procedure, TOLERANCE_MM)
    assert s.returning_covered > 100
    assert s.returning_precision >= 0.9
    assert s.returning_recall >= 0.7
    assert s.true_repasses > 0 and s.found_repasses > 0


# A full-size procedure as `lesionmap synth OUT --frames 1500 --size 320x280 --lesions 5 --seed 7 --speed fast` makes
# it (about 2 minutes to render on 2 cores). 20 mm: the tolerance at which every seed measured in
# docs/topology-format.md reaches the target; this seed also does at 10 mm (0.94 / 0.90).
LONG_TOLERANCE_MM = 20.0


@pytest.fixture(scope="module")
def long_procedure(tmp_path_factory: pytest.TempPathFactory):
    return rendered_and_run(tmp_path_factory, frames=1500, width=320, height=280, lesions=5, seed=7)


def test_a_full_size_procedure_meets_the_target_with_a_dense_entry_map(long_procedure):
    _, result = long_procedure
    assert mapping_revisits(result.node_map) == 0
    # forced checks as far apart as the verifier still passes keep most proto-nodes: rejects were 51
    # of 83 with ColonMapper's fixed 7 and a threshold from neighbouring frames' inliers
    assert len(result.node_map.rejects) < len(result.node_map.nodes)
    s = returning_scores(long_procedure, LONG_TOLERANCE_MM)
    assert s.returning_covered > 600
    assert s.returning_precision >= 0.9
    assert s.returning_recall >= 0.7
    assert s.found_repasses >= 0.5 * s.true_repasses
