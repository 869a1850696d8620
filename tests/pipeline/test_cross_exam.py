"""Linking two small app.synth examinations of one colon: Layer 1 on each, B's frames on A's map, and
the lesion pairs across them (app/pipeline/cross_exam.py)."""

import numpy as np
import pytest

from app.engines.descriptor.shared import shared_columns
from app.engines.embedder.classical import ClassicalEmbedder
from app.evaluation.cross_exam import majority, place_scores
from app.evaluation.identity_synth import gt_observation_tracks
from app.evaluation.topology import node_arc_spans
from app.pipeline.assemble import registry_nodes
from app.pipeline.cross_exam import link
from app.pipeline.identity import IdentityParams, apply_decisions, nodes_for_frames, score_tracks
from app.pipeline.topology import TopologyParams, run_topology
from app.synth import SynthConfig, generate
from app.synth.followup import generate_followup, world_of

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("cross")
    # a colon longer than the frames cover at the realistic speed, so that A's entry map has nodes enough
    # to show an order (at 420 frames the realistic colon is 60 mm, three entry nodes)
    a = generate(SynthConfig(frames=420, width=160, height=144, lesions=2, seed=7, colon_length_mm=110.0), root / "a")
    b = generate_followup(root / "a", root / "b", seed=107)
    out = {}
    for name, truth in (("a", a), ("b", b)):
        result = run_topology(truth.video_path, TopologyParams())
        out[name] = (truth, result.to_json(), result.descriptors)
    return out


def _lesions(truth, doc, embedder, params):
    tracks, gt = gt_observation_tracks(truth, world_of(truth))
    nodes = registry_nodes(doc)
    for t in tracks:
        t.nodes = nodes_for_frames(t.frames, nodes, int(doc["stride"]))
    pairs = score_tracks(tracks, embedder, params, embedder, stride=int(doc["stride"]))
    clustering, _ = apply_decisions([t.track_id for t in tracks], pairs, params)
    return tracks, {les.lesion_id: list(les.tracks) for les in clustering.lesions}, gt


def test_the_correspondence_is_ordered_and_a_lesion_seen_in_both_is_proposed_as_one(pair):
    (ta, doc_a, desc_a), (tb, doc_b, desc_b) = pair["a"], pair["b"]
    embedder, params = ClassicalEmbedder(), IdentityParams()
    tracks_a, lesions_a, gt_a = _lesions(ta, doc_a, embedder, params)
    tracks_b, lesions_b, gt_b = _lesions(tb, doc_b, embedder, params)
    result = link(doc_a, desc_a, doc_b, desc_b, shared_columns(doc_a["descriptor"], desc_a.shape[1]),
                  tracks_a, lesions_a, tracks_b, lesions_b, embedder, params, embedder)
    loc = result.localization

    # place: B's nodes, in B's order, meet A's entry map in order: deeper and deeper while B goes in, then
    # back (a node's slack either way), and each at its own place
    lo_a, hi_a = node_arc_spans(doc_a, ta.arc_length)
    lo_b, hi_b = node_arc_spans(doc_b, tb.arc_length)
    matched = [m for m in loc.matches if m.a_node is not None and m.confidence >= 0.5]
    assert len(matched) >= 0.6 * len(loc.matches) and len(loc.map_nodes) >= 3
    seq = np.array([m.a_node for m in matched])
    peak = int(np.argmax(seq))
    assert np.all(np.diff(seq[:peak + 1]) >= -1) and np.all(np.diff(seq[peak:]) <= 1)
    assert seq[peak] >= max(loc.map_nodes) - 1 and seq[0] <= 1 and seq[-1] <= 1
    arc_b = np.array([(lo_b[m.b_node] + hi_b[m.b_node]) / 2 for m in matched])
    arc_a = np.array([(lo_a[m.a_node] + hi_a[m.a_node]) / 2 for m in matched])
    assert np.mean(np.abs(arc_b - arc_a) <= 20.0) >= 0.9
    scores = place_scores(loc.frame_node, result.stride_b, doc_a, loc.map_nodes, ta.arc_length, tb.arc_length,
                          tb.phase != "insertion", 20.0)
    assert scores["precision"] >= 0.9 and scores["recall"] >= 0.5

    # identity: every auto-merge joins one GT lesion, and one lesion seen in both is auto-merged
    uid_a = {k: majority([gt_a[t] for t in v]) for k, v in lesions_a.items()}
    uid_b = {k: majority([gt_b[t] for t in v]) for k, v in lesions_b.items()}
    merged = [p for p in result.pairs if p.proposal == "auto-merge"]
    assert merged and all(uid_a[p.a] == uid_b[p.b] for p in merged)
    assert not [p for p in result.pairs if p.proposal == "reject" and uid_a[p.a] == uid_b[p.b]]
    # within-procedure lesions are the units, as each procedure's identity left them
    assert {p.a for p in result.pairs} == set(lesions_a) and {p.b for p in result.pairs} == set(lesions_b)
