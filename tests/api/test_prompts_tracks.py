"""Layer 2 through the API: prompts (drawn, JSON, VOC import all-or-nothing), tracking, masks."""

from __future__ import annotations

import pytest

from tests.utils.videos import blob_box

VOC = """<annotation><filename>{name}</filename><size><width>160</width><height>120</height></size>
<object><name>lesion</name><unique_id>case_1</unique_id>
<bndbox><ymax>{y1}</ymax><xmin>{x0}</xmin><ymin>{y0}</ymin><xmax>{x1}</xmax></bndbox></object></annotation>"""


def test_draw_move_delete_prompt(client, procedure):
    pid = procedure["id"]
    created = client.post(f"/api/procedures/{pid}/prompts", json={"frame": 5, "box": blob_box(5), "label": "p"})
    assert created.status_code == 201 and created.json()["source"] == "api"
    prompt_id = created.json()["id"]
    moved = client.patch(f"/api/prompts/{prompt_id}", json={"box": [1, 2, 30, 40]})
    assert moved.status_code == 200 and [moved.json()[k] for k in ("x0", "y0", "x1", "y1")] == [1, 2, 30, 40]
    assert moved.json()["label"] == "p"
    assert client.get(f"/api/procedures/{pid}/prompts", params={"frame": 5}).json()[0]["id"] == prompt_id
    assert client.delete(f"/api/prompts/{prompt_id}").status_code == 204
    assert client.get(f"/api/prompts/{prompt_id}").status_code == 404


@pytest.mark.parametrize("body, words", [
    ({"frame": 5, "box": [10, 10, 5, 5]}, "empty"),
    ({"frame": 5, "box": [0, 0, 500, 50]}, "frame width"),
    ({"frame": 99, "box": [0, 0, 5, 5]}, "beyond"),
])
def test_bad_prompts_are_422(client, procedure, body, words):
    response = client.post(f"/api/procedures/{procedure['id']}/prompts", json=body)
    assert response.status_code == 422 and words in response.json()["detail"]


def test_json_import_is_all_or_nothing(client, procedure):
    pid = procedure["id"]
    bad = client.post(f"/api/procedures/{pid}/prompts/json",
                      json=[{"frame": 1, "box": blob_box(1)}, {"frame": 2, "box": [5, 5, 1, 1]}])
    assert bad.status_code == 422 and "body[1]" in str(bad.json()["detail"]["problems"])
    assert client.get(f"/api/procedures/{pid}/prompts").json() == []
    ok = client.post(f"/api/procedures/{pid}/prompts/json", json=[{"frame": 1, "box": blob_box(1), "label": "x"}])
    assert ok.status_code == 201 and ok.json()["prompts_created"] == 1


def _voc(name, box):
    x0, y0, x1, y1 = box
    return (name, VOC.format(name=name, x0=x0, y0=y0, x1=x1, y1=y1).encode(), "application/xml")


def test_voc_import_seeds_appearances_and_names_bad_files(client, procedure):
    pid = procedure["id"]
    files = [("files", _voc(f"frame_{i:05d}.xml", blob_box(i))) for i in range(3, 8)]
    broken = files + [("files", ("frame_00009.xml", b"<annotation><object>", "application/xml"))]
    refused = client.post(f"/api/procedures/{pid}/prompts/voc", files=broken)
    assert refused.status_code == 422
    assert [p[0] for p in refused.json()["detail"]["problems"]] == ["frame_00009.xml"]
    assert client.get(f"/api/procedures/{pid}/prompts").json() == []
    imported = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
    assert imported.status_code == 201, imported.text
    assert imported.json()["boxes_read"] == 5 and imported.json()["prompts_created"] == 1
    prompt = imported.json()["prompts"][0]
    assert prompt["frame"] == 3 and prompt["source"] == "voc" and prompt["unique_id"] == "case_1"


def test_track_a_prompt(client, procedure):
    pid = procedure["id"]
    prompt = client.post(f"/api/procedures/{pid}/prompts", json={"frame": 10, "box": blob_box(10)}).json()
    job = client.post(f"/api/procedures/{pid}/tracking", json={})
    assert job.status_code == 202 and job.json()["status"] == "done", job.json()["error"]
    tracks = client.get(f"/api/procedures/{pid}/tracks").json()
    assert len(tracks) == 1 and tracks[0]["prompt_id"] == prompt["id"]
    track = client.get(f"/api/tracks/{tracks[0]['id']}").json()
    frames = track["frames"]
    assert 10 in frames["frame"] and track["tracked_frames"] >= 10
    assert track["first_frame"] <= 10 <= track["last_frame"]
    assert track["nodes"]["variant"] == "entry_tp050"  # topology ran after ingest
    at = frames["frame"].index(10)
    assert frames["box"][at][0] == pytest.approx(blob_box(10)[0], abs=6)
    mask = client.get(f"/api/tracks/{tracks[0]['id']}/masks/10.png")
    assert mask.status_code == 200 and mask.content[:4] == b"\x89PNG"
    assert client.get(f"/api/tracks/{tracks[0]['id']}/masks/999.png").status_code == 404
    # Tracking again with nothing new to track is a no-op; re-tracking the prompt replaces its track.
    again = client.post(f"/api/procedures/{pid}/tracking", json={"prompt_ids": [prompt["id"]]}).json()
    assert again["status"] == "done"
    replaced = client.get(f"/api/procedures/{pid}/tracks").json()
    assert len(replaced) == 1 and replaced[0]["created_at"] > tracks[0]["created_at"]
    assert client.post(f"/api/procedures/{pid}/tracking", json={"prompt_ids": [999999]}).status_code == 422


def test_tracking_is_followed_by_local3d(client, procedure):
    from plyfile import PlyData

    from app.pipeline.local3d import point_clouds, read_viser

    pid = procedure["id"]
    client.post(f"/api/procedures/{pid}/prompts", json={"frame": 10, "box": blob_box(10)})
    client.post(f"/api/procedures/{pid}/tracking", json={})
    jobs = {j["stage"]: j for j in client.get(f"/api/procedures/{pid}/jobs").json()["data"]}
    assert jobs["local3d"]["status"] == "done", jobs["local3d"]["error"]
    track = client.get(f"/api/procedures/{pid}/tracks").json()[0]
    cloud = client.get(f"/api/tracks/{track['id']}/local3d").json()
    assert cloud["scale"] == "relative" and cloud["point_count"] > 0
    assert track["quality"]["local3d"]["point_count"] == cloud["point_count"]
    ply = client.get(f"/api/tracks/{track['id']}/local3d/cloud.ply")
    assert ply.status_code == 200
    import io

    assert PlyData.read(io.BytesIO(ply.content))["vertex"].count == cloud["point_count"]
    scene = client.get(f"/api/tracks/{track['id']}/local3d/cloud.viser").content
    clouds = point_clouds(read_viser(scene))
    assert sum(len(p) for p, _ in clouds.values()) == cloud["point_count"]
    assert client.get(f"/api/tracks/{track['id']}/local3d/cloud.obj").status_code == 404
    assert client.get("/viser-client/").status_code == 200
