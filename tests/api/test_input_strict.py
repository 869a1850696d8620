"""JSON's true and false are not numbers: a body that gives one where a number belongs is a 422 naming
the field, not read as 0 or 1 (a cut "at frame false" moved the cut to frame 0)."""

from __future__ import annotations

import pytest


def _names(response) -> set[str]:
    return {str(step) for e in response.json()["detail"] for step in e["loc"]}


@pytest.mark.parametrize("value", [False, True, "3", 3.0])
def test_the_cut_takes_an_integer_frame_only(client, panning_procedure, value):
    pid = panning_procedure["id"]
    before = client.get(f"/api/procedures/{pid}/topology").json()["entry_cut_frame"]
    response = client.post(f"/api/procedures/{pid}/topology/cut", json={"video_frame": value})
    assert response.status_code == 422 and "video_frame" in _names(response), response.text
    assert client.get(f"/api/procedures/{pid}/topology").json()["entry_cut_frame"] == before


@pytest.mark.parametrize("body, field", [({"frame": False, "box": [1, 1, 9, 9]}, "frame"),
                                         ({"frame": 1, "box": [True, 1, 9, 9]}, "box")])
def test_a_prompt_takes_numbers_not_booleans(client, procedure, body, field):
    response = client.post(f"/api/procedures/{procedure['id']}/prompts", json=body)
    assert response.status_code == 422 and field in _names(response), response.text
    # Whole numbers are still numbers for a box.
    assert client.post(f"/api/procedures/{procedure['id']}/prompts",
                       json={"frame": 1, "box": [1, 1.5, 9, 9]}).status_code == 201


def test_tracking_and_jobs_take_integer_ids_only(client, procedure):
    pid = procedure["id"]
    response = client.post(f"/api/procedures/{pid}/tracking", json={"prompt_ids": [True]})
    assert response.status_code == 422 and "prompt_ids" in _names(response)
    response = client.post(f"/api/procedures/{pid}/jobs", json={"stage": "tracking", "params": {"prompt_ids": [True]}})
    assert response.status_code == 422 and "bad params" in response.text


def test_a_decision_and_an_upload_take_integers_only(client, seen_twice, no_upload_leftovers):
    pair = client.get(f"/api/procedures/{seen_twice}/identity/pairs").json()[0]
    response = client.post(f"/api/procedures/{seen_twice}/identity/decisions",
                           json={"a": True, "b": pair["b"], "action": "reject"})
    assert response.status_code == 422 and "a" in _names(response)
    response = client.post("/api/uploads", json={"filename": "clip.mp4", "size": True})
    assert response.status_code == 422 and "size" in _names(response)
