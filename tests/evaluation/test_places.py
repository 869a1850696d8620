"""Scoring against a true place per frame (places.json), on a hand-made case whose answers are
counted by hand below."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from app.evaluation.places import load_places, map_positions, rescaled_copy, score_places, score_variant
from app.pipeline import video

# frames 0-9 insertion (z 0, 10, ..., 90), 10-19 withdrawal (z 95, 85, ..., 5)
Z = [10.0 * f for f in range(10)] + [95.0 - 10.0 * k for k in range(10)]


def node(i, views):
    return {"id": i, "first_frame": views[0], "last_frame": views[-1], "first_registry": views[0],
            "last_registry": views[-1], "view_frames": views, "view_registry": views}


def variant(kind, nodes, events=()):
    return {"map": kind, "gate": 0.5, "assignments": {"video_frame": list(range(20)),
                                                      "registry_index": list(range(20)), "node": nodes},
            "revisit_events": {"gap_threshold": 150, "video_frame": list(events)}}


def doc():
    # node z-ranges: 0 [0, 10], 1 [30, 40], 2 [60, 70]; node 3 [55, 65] starts after the cut (frame 10)
    nodes = [node(0, [0, 1]), node(1, [3, 4]), node(2, [6, 7]), node(3, [13, 14])]
    insertion = [0] * 10                 # wrong for most insertion frames: they must not count
    entry = insertion + [None, 2, 2, 2, 1, 1, None, 0, 0, 0]
    full = insertion + [3, None, None, 3, None, None, None, None, None, None]
    return {"nodes": nodes, "entry_cut": {"video_frame": 10, "registry_index": 10},
            "variants": {"entry_tp050": variant("entry", entry, events=(5, 12, 18)),
                         "entry_tp033": variant("entry", entry),
                         "full_tp050": variant("full", full)}}


@pytest.fixture
def places(tmp_path):
    (tmp_path / "places.json").write_text(json.dumps(
        {"fps": 25, "width": 32, "height": 28, "frames": 20, "insertion_end": 10, "z_mm": Z}))
    return load_places(tmp_path)


def test_entry_map_scores_at_10_and_20_mm(places):
    at10, at20 = score_variant(doc(), "entry_tp050", places, 10.0), score_variant(doc(), "entry_tp050", places, 20.0)
    # 10 mm: covered = z 75, 65, 55 (node 2), 45, 35, 25 (node 1), 15, 5 (node 0); 95 and 85 are not.
    # assigned 11..15, 17..19; correct 12, 13 (node 2), 15 (node 1), 18, 19 (node 0)
    assert (at10.withdrawal, at10.assigned, at10.covered, at10.correct) == (10, 8, 8, 5)
    assert at10.precision == pytest.approx(5 / 8) and at10.recall == pytest.approx(5 / 8)
    assert at10.localized == pytest.approx(0.8) and at10.map_nodes == 3
    # 20 mm: everything but z 95 is covered; 11 (85 in [40, 90]), 14 (55 in [10, 60]) and 17 (25 in
    # [-20, 30]) become correct as well
    assert (at20.covered, at20.correct) == (9, 8)
    assert at20.precision == pytest.approx(1.0) and at20.recall == pytest.approx(8 / 9)
    assert (at10.events, at10.withdrawal_events) == (3, 2)


def test_full_map_holds_the_node_started_after_the_cut(places):
    s = score_variant(doc(), "full_tp050", places, 10.0)
    # frame 10 (z 95) at node 3 [55, 65] is wrong, frame 13 (z 65) right; coverage unchanged (node 3
    # covers 45-75, already covered by nodes 1 and 2)
    assert (s.map_nodes, s.assigned, s.correct, s.covered) == (4, 2, 1, 8)
    assert s.precision == pytest.approx(0.5) and s.recall == pytest.approx(1 / 8)


def test_entry_map_counts_a_node_starting_at_the_cut(places):
    d = doc()
    assert map_positions(d, "entry_tp050") == [0, 1, 2]
    d["entry_cut"]["video_frame"] = 13
    assert map_positions(d, "entry_tp050") == [0, 1, 2, 3]


def test_every_variant_at_both_tolerances(places):
    rows = score_places(doc(), places)
    assert [(r.variant, r.tolerance_mm) for r in rows] == [
        (v, t) for v in ("entry_tp050", "entry_tp033", "full_tp050") for t in (10.0, 20.0)]


def test_places_must_match_the_video(tmp_path):
    (tmp_path / "places.json").write_text(json.dumps({"frames": 30, "insertion_end": 10, "z_mm": Z}))
    with pytest.raises(ValueError, match="20 z_mm values for 30 frames"):
        load_places(tmp_path)
    (tmp_path / "places.json").write_text(json.dumps({"frames": 12, "insertion_end": 5, "z_mm": Z[:12]}))
    with pytest.raises(ValueError, match="assignments reach frame 19"):
        score_places(doc(), load_places(tmp_path))


def test_rescaled_copy_keeps_frames_and_places(tmp_path):
    from app.synth.writer import VideoWriter

    src = tmp_path / "case"
    src.mkdir()
    w = VideoWriter(src / "video.mp4", SimpleNamespace(fps=25, width=64, height=56, crf=18))
    rng = np.random.default_rng(0)
    for _ in range(6):
        w.write(rng.integers(0, 255, (56, 64, 3), dtype=np.uint8))
    w.close()
    (src / "places.json").write_text(json.dumps({"frames": 6, "insertion_end": 3, "z_mm": [0, 1, 2, 2, 1, 0]}))
    out = rescaled_copy(src, (32, 28), tmp_path / "cache")
    info = video.probe(out / "video.mp4")
    assert (info.width, info.height, info.frame_count) == (32, 28, 6)
    assert load_places(out).insertion_end == 3
    assert rescaled_copy(src, (32, 28), tmp_path / "cache") == out      # cached
