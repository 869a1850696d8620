"""The sightings search: where it looks (Layer 1's place first, then a stride, within budgets), what
it drops (frames the track or another track covers, dismissed places, patterns fixed to the screen),
and on a small app.synth procedure, that a lesion seen twice and prompted once gets a proposal on its
second appearance."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.pipeline.identity import TrackInput, TrackView
from app.pipeline.proposals import Hit, ProposalParams, SearchTrack, candidate_frames, search_track
from app.values import box_iou


def _track(frames, nodes, box=(40.0, 40.0, 60.0, 60.0)) -> TrackInput:
    view = TrackView(frames[0], np.zeros((8, 8, 3), np.uint8), np.ones((8, 8), bool), "representative")
    return TrackInput(track_id=1, frames=np.array(frames), outside=np.zeros(len(frames), bool), views=[view],
                      nodes=np.array(nodes), boxes=np.array([box] * len(frames)))


class PlantedScanner:
    """Finds the lesion where the test planted it (frame -> box); elsewhere a weak hit."""

    name, version = "planted", "1"

    def __init__(self, planted: dict[int, tuple], weak_box=(0.0, 0.0, 20.0, 20.0)):
        self.planted, self.weak_box, self.scanned = planted, weak_box, []

    def templates(self, rgb, box):
        return np.zeros((1, 1, 4, 4), np.float32)

    def scan(self, rgb, templates, sizes, top):
        frame = int(rgb[0, 0, 0]) * 256 + int(rgb[0, 0, 1])
        self.scanned.append(frame)
        if frame in self.planted:
            return [Hit(self.planted[frame], 0.74)]
        return [Hit(self.weak_box, 0.40)]


def _frames(wanted):
    for f in wanted:
        rgb = np.zeros((100, 100, 3), np.uint8)
        rgb[0, 0, 0], rgb[0, 0, 1] = divmod(f, 256)
        yield f, rgb


def test_the_track_s_place_is_searched_first_then_a_stride_within_budget():
    nodes = np.full(2000, 5)
    nodes[:100] = 1         # the track's place: frames 0-99 ...
    nodes[1500:1600] = 1    # ... and the scope's second pass
    nodes[1700:1710] = 2    # one node on: within place_hops
    track = _track(list(range(20, 60)), [1] * 40)
    params = ProposalParams(place_frames=50, stride_frames=30, exclude_gap=10)
    first, rest = candidate_frames(track, nodes, 1, 2000, params)
    assert len(first) == 50 and len(rest) == 30
    assert all(0 <= f < 10 or 70 <= f < 100 or 1500 <= f < 1600 or 1700 <= f < 1710 for f in first)
    assert not any(10 <= f < 70 for f in first + rest)  # the track's own frames and the gap beside them
    assert not set(first) & set(rest) and max(rest) > 1900


def test_a_planted_second_sighting_is_proposed_and_dismissed_or_covered_places_are_not():
    nodes = np.full(1000, 7)
    nodes[0:100] = 3
    nodes[600:700] = 3
    track = _track(list(range(30, 60)), [3] * 30)
    planted = {f: (50.0 + f - 640, 42.0, 70.0 + f - 640, 62.0) for f in range(630, 650)}
    target = SearchTrack(track, [(np.zeros((100, 100, 3), np.uint8), (40.0, 40.0, 60.0, 60.0))])
    scanner = PlantedScanner(planted)
    found = search_track(target, _frames, scanner, nodes, 1, 1000, ProposalParams(place_frames=60, stride_frames=20))
    assert found and 630 <= found[0].frame < 650
    assert box_iou(found[0].box, planted[found[0].frame]) == 1.0
    assert found[0].components["place"] == 1.0 and found[0].components["size"] == 1.0
    assert all(p.score < found[0].score for p in found[1:])
    again = search_track(target, _frames, PlantedScanner(planted), nodes, 1, 1000,
                         ProposalParams(place_frames=60, stride_frames=20), dismissed=[found[0].frame])
    assert not any(630 <= p.frame < 650 for p in again)
    covered = {f: [b] for f, b in planted.items()}
    tracked = search_track(target, _frames, PlantedScanner(planted), nodes, 1, 1000,
                           ProposalParams(place_frames=60, stride_frames=20), covered=covered)
    assert not any(630 <= p.frame < 650 for p in tracked)


def test_a_pattern_fixed_to_the_screen_is_not_proposed():
    """The same box in every sighting (the field of view's corner) is the screen's, not the colon's."""
    nodes = np.full(1000, 3)
    track = _track(list(range(30, 60)), [3] * 30)
    corner = (80.0, 80.0, 100.0, 100.0)
    planted = {f: corner for f in range(100, 1000, 7)}
    target = SearchTrack(track, [(np.zeros((100, 100, 3), np.uint8), (40.0, 40.0, 60.0, 60.0))])
    assert search_track(target, _frames, PlantedScanner(planted), nodes, 1, 1000) == []


def test_the_search_cost_is_bounded_whatever_the_length():
    nodes = np.full(45_000, 3)
    track = _track(list(range(30, 60)), [3] * 30)
    target = SearchTrack(track, [(np.zeros((100, 100, 3), np.uint8), (40.0, 40.0, 60.0, 60.0))])
    scanner = PlantedScanner({})
    params = ProposalParams()
    search_track(target, _frames, scanner, nodes, 1, 45_000, params)
    bound = params.place_frames + params.stride_frames + params.refine_best * params.refine_frames * 2
    assert len(scanner.scanned) <= bound


@pytest.mark.slow
def test_a_lesion_seen_twice_and_prompted_once_gets_a_proposal_on_its_second_appearance(tmp_path):
    """app.synth seed 9: lesion 1 is seen in frames 0-15 and again in 208-239; only frame 0 is boxed
    (a box from the generator's VOC file, as a physician's). Ground truth scores the result only."""
    from app.cli import main
    from app.synth.config import SynthConfig
    from app.synth.writer import generate

    truth = generate(SynthConfig(speed="fast", frames=240, width=160, height=144, lesions=2, seed=9),
                     tmp_path / "synth")
    observations = {les["unique_id"]: les["observations"] for les in truth.manifest["lesions"]}
    first, second = observations["synth9_1"]
    (uid, box), = [(u, b) for u, b in truth.boxes(first["first"]) if u == "synth9_1"]
    prompts = tmp_path / "prompts.json"
    prompts.write_text(json.dumps([{"frame": first["first"], "box": list(box)}]))
    out = tmp_path / "run"
    assert main(["analyze", str(truth.video_path), "--out", str(out), "--prompts", str(prompts), "--propose"]) == 0
    proposals = json.loads(Path(out / "proposals.json").read_text())["proposals"]
    track = json.loads((out / "tracks.json").read_text())["tracks"][0]
    assert track["last"] < second["first"]  # the track itself does not reach the second appearance

    def lands(p):
        gt = dict(truth.boxes(p["frame"])).get("synth9_1")
        return second["first"] <= p["frame"] <= second["last"] and gt is not None and box_iou(tuple(p["box"]), gt) >= 0.3

    assert any(lands(p) for p in proposals if p["track_id"] == track["id"] and p["rank"] <= 5), proposals
