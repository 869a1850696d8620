"""The manifest's counting of re-observations and revisits."""

import numpy as np

from app.synth.observations import lesion_observations, place_visits, runs


def test_runs_merge_short_gaps_only():
    # gap = how many missing frames may lie inside one run
    assert runs([1, 2, 3, 5, 6, 12], gap=0) == [[1, 3], [5, 6], [12, 12]]
    assert runs([1, 2, 3, 5, 6, 12], gap=1) == [[1, 6], [12, 12]]
    assert runs([1, 2, 3, 5, 6, 12], gap=5) == [[1, 12]]
    assert runs([], gap=3) == []


def test_a_lesion_seen_twice_counts_one_re_observation():
    boxes = [[]] * 10
    boxes = [list(b) for b in boxes]
    for f in (1, 2, 3, 7, 8):
        boxes[f].append(("v_1", (0, 0, 1, 1)))
    phase = np.array(["insertion"] * 5 + ["withdrawal"] * 5)
    obs = lesion_observations(boxes, ["v_1", "v_2"], gap=2, phase=phase)
    assert obs["v_1"]["re_observations"] == 1 and obs["v_1"]["frames_visible"] == 5
    assert obs["v_1"]["seen_on_insertion"] and obs["v_1"]["seen_on_withdrawal"]
    assert obs["v_2"] == {"frames_visible": 0, "observations": [], "re_observations": 0,
                          "seen_on_insertion": False, "seen_on_withdrawal": False}


def test_a_return_to_a_place_is_a_revisit():
    s = np.array([1, 5, 12, 18, 25, 14, 6, 13])      # 10 mm bins: 0 0 1 1 2 1 0 1
    places = place_visits(s, 10.0, ["rectum"] * len(s))
    by = {p["place"]: p for p in places}
    assert by[0]["visits"] == [[0, 1], [6, 6]] and by[0]["revisit_frames"] == [6]
    assert by[1]["visits"] == [[2, 3], [5, 5], [7, 7]] and by[1]["revisit_frames"] == [5, 7]
    assert by[2]["revisit_frames"] == []
