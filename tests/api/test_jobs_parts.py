"""A fanned-out stage through the jobs API: each part job names its stage's job (parent_id) and the
track it works on (params), which is how the browser groups "tracking 2 of 2 tracks" under its stage."""

from __future__ import annotations

from tests.utils.videos import blob_box


def test_part_jobs_name_their_stage_job_and_their_prompt(client, seen_twice):
    jobs = client.get(f"/api/procedures/{seen_twice}/jobs").json()["data"]
    by_id = {j["id"]: j for j in jobs}
    tracking = [j for j in jobs if j["stage"] == "tracking"]
    assert len(tracking) == 1 and tracking[0]["parent_id"] is None and tracking[0]["status"] == "done"
    parts = [j for j in jobs if j["parent_id"] == tracking[0]["id"]]
    prompts = {p["id"] for p in client.get(f"/api/procedures/{seen_twice}/prompts").json()}
    assert len(parts) == 2 and {p["params"]["prompt_id"] for p in parts} == prompts
    assert all(p["stage"] == "tracking.prompt" and p["status"] == "done" and p["progress"] == 1.0 for p in parts)
    # Layer 3 fans out per track in the same way; every part's parent is a stage's job, never a part.
    local3d = [j for j in jobs if j["parent_id"] is not None and by_id[j["parent_id"]]["stage"] == "local3d"]
    assert local3d and all("track_id" in j["params"] for j in local3d)
    assert all(by_id[j["parent_id"]]["parent_id"] is None for j in jobs if j["parent_id"] is not None)
    one = client.get(f"/api/jobs/{parts[0]['id']}").json()
    assert one["parent_id"] == tracking[0]["id"]


def test_the_job_schema_names_parent_id(client):
    schema = client.get("/openapi.json").json()["components"]["schemas"]["JobPublic"]
    assert "parent_id" in schema["properties"]
    assert {"type": "null"} in schema["properties"]["parent_id"]["anyOf"]


def test_a_stage_with_nothing_to_fan_out_has_no_parts(client, procedure):
    pid = procedure["id"]
    assert client.post(f"/api/procedures/{pid}/prompts", json={"frame": 3, "box": blob_box(3)}).status_code == 201
    first = client.post(f"/api/procedures/{pid}/tracking", json={}).json()
    again = client.post(f"/api/procedures/{pid}/tracking", json={}).json()  # every box has its track
    assert first["status"] == again["status"] == "done"
    jobs = client.get(f"/api/procedures/{pid}/jobs").json()["data"]
    assert [j for j in jobs if j["parent_id"] == again["id"]] == []
    assert len([j for j in jobs if j["parent_id"] == first["id"]]) == 1
