"""Layer 1 end to end on a forward-then-back strip procedure (360 frames, 256x224)."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

import app
from app.engines.descriptor.classical import ClassicalDescriptor, ClassicalParams
from app.evaluation.topology import evaluate_topology, evaluate_variant
from app.pipeline.topology import (
    ADOPTED,
    TopologyCancelled,
    TopologyParams,
    load_descriptors,
    load_node_map,
    relocalize,
    run_topology,
)

TOLERANCE = 60.0   # strip pixels: a quarter of what one frame sees (246 px of strip)


def test_mapping_alone_has_zero_revisits(strip_result):
    doc = strip_result.to_json()
    assert doc["mapping"]["revisits"] == 0
    assert len(doc["nodes"]) >= 6
    growth = np.array(doc["node_growth"]["nodes"])
    assert (np.diff(growth) >= 0).all()


def test_entry_map_localization_finds_the_repasses(strip_result, strip):
    doc = strip_result.to_json()
    s = evaluate_variant(doc, ADOPTED, strip.arc_length, TOLERANCE)
    assert s.true_repasses > 50
    assert s.event_precision >= 0.9
    assert s.repass_recall >= 0.7
    assert s.precision >= 0.9
    assert doc["variants"][ADOPTED]["summary"]["events"] > 0


def test_variants_differ_in_map_and_gate_only(strip_result, strip):
    doc = strip_result.to_json()
    v = doc["variants"]
    assert set(v) == {"entry_tp050", "entry_tp033", "full_tp050"}
    assert v["full_tp050"]["map_nodes"] == len(doc["nodes"]) > v["entry_tp050"]["map_nodes"]
    assert v["entry_tp033"]["map_nodes"] == v["entry_tp050"]["map_nodes"]
    # a laxer gate localizes at least as many frames on the same map
    assert (v["entry_tp033"]["summary"]["localized_fraction"]
            >= v["entry_tp050"]["summary"]["localized_fraction"])
    # on the full map a re-passing frame mostly finds its own recent withdrawal node: fewer true re-passes
    # are reported as events than on the entry map
    full = evaluate_variant(doc, "full_tp050", strip.arc_length, TOLERANCE)
    entry = evaluate_variant(doc, "entry_tp050", strip.arc_length, TOLERANCE)
    assert full.repass_recall < entry.repass_recall


def test_document_matches_its_schema_and_uses_video_frames(strip_result):
    from pathlib import Path

    schema = json.loads((Path(app.__file__).parent / "schemas" / "topology.schema.json").read_text())
    doc = json.loads(json.dumps(strip_result.to_json()))
    jsonschema.validate(doc, schema)
    a = doc["variants"][ADOPTED]["assignments"]
    assert len(a["video_frame"]) == len(a["node"]) == len(a["mass"]) == strip_result.registry.size
    assert doc["params"]["mapping"]["tau_s"] == doc["calibration"]["tau_s"]
    assert doc["params"]["min_inliers"] == doc["calibration"]["min_inliers"]
    assert doc["params"]["mapping"]["max_skipped"] == doc["calibration"]["max_skipped"]


def test_node_of_frame_gives_mapping_and_localization(strip_result):
    m = strip_result.mapping_node_of_frame()
    loc = strip_result.node_of_frame(ADOPTED)
    assert m.shape == loc.shape == (strip_result.registry.size,)
    late = np.arange(loc.size) > strip_result.cut + 30
    # withdrawal frames come back to entry-map nodes: earlier ids than mapping gave them
    assert (loc[late & (loc >= 0)] < m[late & (loc >= 0)].clip(min=0) + 1).mean() > 0.5


def test_relocalize_from_stored_artifacts_with_a_moved_cut(strip_result, tmp_path):
    paths = strip_result.save(tmp_path)
    doc = json.loads(paths["topology"].read_text())
    d = load_descriptors(paths["descriptors"])
    node_map = load_node_map(doc)
    same = relocalize(d, node_map, strip_result.cut, strip_result.params.localization,
                      strip_result.params.revisit_gap)
    np.testing.assert_array_equal(same[ADOPTED].localization.node,
                                  strip_result.variants[ADOPTED].localization.node)
    later = relocalize(d, node_map, strip_result.cut + 60, strip_result.params.localization)
    assert len(later[ADOPTED].node_ids) > len(same[ADOPTED].node_ids)


def test_progress_reported_and_cancel_stops_between_steps(strip):
    seen: list[float] = []
    run_topology(strip.video_path, TopologyParams(stride=2, work_width=128),
                 progress=lambda f, msg: seen.append(f))
    assert seen and seen[-1] == 1.0 and seen == sorted(seen)
    with pytest.raises(TopologyCancelled):
        run_topology(strip.video_path, TopologyParams(stride=2, work_width=128), cancelled=lambda: True)


def test_evaluation_report_has_every_variant(strip_result, strip):
    rep = evaluate_topology(strip_result.to_json(), strip.arc_length, TOLERANCE)
    assert [r["variant"] for r in rep["variants"]] == ["entry_tp050", "entry_tp033", "full_tp050"]
    assert rep["mapping_revisits"] == 0


def test_params_round_trip_through_the_document(strip_result):
    doc = json.loads(json.dumps(strip_result.to_json()))
    assert TopologyParams.from_json(doc["params"]) == strip_result.params


def test_a_video_narrower_than_the_working_width_is_scaled_up_to_it(tmp_path):
    """At 128x112 ORB's 31-pixel patch and edge margin left a strip of 66 x 50 pixels to find corners
    in, and the verifier's calibrated thresholds sat at their floors (independent renderer at 128x112:
    min_inliers 10, max_skipped 4, 74 nodes and 51 rejects where 320x280 had 36 and 15). Scaled up to
    the working width, every pixel size means the same share of the view."""
    from app.pipeline.topology.run import decode_features
    from tests.pipeline.topology.strip_video import make_strip_video

    small = make_strip_video(tmp_path, frames=40, size=(128, 112), travel=60.0)
    from app.engines.descriptor.classical import ClassicalDescriptor, ClassicalParams

    registry, fov, store, _ = decode_features(small.video_path, TopologyParams(stride=1, work_width=256),
                                              ClassicalDescriptor(ClassicalParams(polar_weight=0.0)))
    assert registry.source_size == (128, 112) and registry.work_size == (256, 224)
    assert fov.mask.shape == (224, 256)
    assert np.median([k.count for k in store.keys]) > 100


def test_the_revisit_gap_is_counted_in_the_procedures_own_temporal_scale(strip_result, strip):
    """revisit_gap was 150 registry frames whatever the video: at stride 2 (or at half the camera
    speed) that is another stretch of colon. Counted in seq_step units, the same procedure at stride 2
    gets about half the registry frames, the same share of the procedure."""
    assert strip_result.params.revisit_gap == round(30 * strip_result.calibration.seq_step)
    halved = run_topology(strip.video_path, TopologyParams(stride=2, work_width=256),
                          ClassicalDescriptor(ClassicalParams(polar_weight=0.0)))
    assert halved.params.revisit_gap == round(30 * halved.calibration.seq_step)
    ratio = halved.params.revisit_gap * 2 / strip_result.params.revisit_gap
    assert 0.6 <= ratio <= 1.5
    doc = halved.to_json()
    assert doc["params"]["revisit_gap"] == halved.params.revisit_gap
    assert doc["variants"][ADOPTED]["revisit_events"]["gap_threshold"] == halved.params.revisit_gap
    fixed = run_topology(strip.video_path, TopologyParams(stride=2, work_width=256, revisit_gap=150),
                         ClassicalDescriptor(ClassicalParams(polar_weight=0.0)))
    assert fixed.params.revisit_gap == 150          # a gap given in frames is kept
