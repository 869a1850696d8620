"""Layer 1 through the API: upload -> ingest -> topology (real classical engine, immediate queue)."""

from __future__ import annotations

import pytest


@pytest.fixture
def procedure(panning_procedure):
    return panning_procedure


def test_topology_runs_after_ingest(client, procedure):
    jobs = {j["stage"]: j for j in client.get(f"/api/procedures/{procedure['id']}/jobs").json()["data"]}
    assert jobs["topology"]["status"] == "done", jobs["topology"]["error"]
    assert jobs["topology"]["engine_name"] == "classical"
    run = client.get(f"/api/procedures/{procedure['id']}/topology").json()
    assert run["registry_size"] == 80 and run["stride"] == 1
    assert [v["variant"] for v in run["variant_table"]] == ["entry_tp050", "entry_tp033", "full_tp050"]
    assert run["entry_cut_frame"] == 40 and run["cut_source"] == "median"
    nodes = client.get(f"/api/procedures/{procedure['id']}/topology/nodes").json()
    assert len(nodes) == run["node_count"]
    for node in nodes:
        assert node["first_frame"] <= node["key_frame"] <= node["last_frame"]
    assignments = client.get(f"/api/procedures/{procedure['id']}/topology/assignments",
                             params={"variant": "full_tp050"}).json()
    assert assignments["variant"] == "full_tp050"
    assert len(assignments["video_frame"]) == len(assignments["node"]) == len(assignments["mass"])
    revisits = client.get(f"/api/procedures/{procedure['id']}/topology/revisits").json()
    assert revisits["count"] == run["variant_table"][0]["events"]
    growth = client.get(f"/api/procedures/{procedure['id']}/topology/growth").json()
    assert growth["nodes"][-1] == run["node_count"]
    missing = client.get(f"/api/procedures/{procedure['id']}/topology/assignments", params={"variant": "x"})
    assert missing.status_code == 404


def test_moving_the_cut_relocalizes(client, procedure):
    response = client.post(f"/api/procedures/{procedure['id']}/topology/cut", json={"video_frame": 60})
    assert response.status_code == 202 and response.json()["stage"] == "localize"
    assert response.json()["status"] == "done", response.json()["error"]
    run = client.get(f"/api/procedures/{procedure['id']}/topology").json()
    assert (run["entry_cut_frame"], run["cut_source"]) == (60, "physician")
    too_far = client.post(f"/api/procedures/{procedure['id']}/topology/cut", json={"video_frame": 10_000})
    assert too_far.status_code == 422


def test_frames_are_exact_jpegs(client, procedure):
    import cv2
    import numpy as np

    from app.pipeline.video import read_frames

    response = client.get(f"/api/procedures/{procedure['id']}/frames/57.jpg")
    assert response.status_code == 200 and response.headers["content-type"] == "image/jpeg"
    assert response.headers["x-video-frame"] == "57"
    jpeg = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    from app.core.config import get_settings
    from app.models import Procedure  # noqa: F401

    video = next((get_settings().data_dir / "videos").glob(f"{procedure['sha256']}.*"))
    truth = read_frames(video, [57])[57]
    assert np.abs(jpeg.astype(int) - truth.astype(int)).mean() < 6  # JPEG loss only: the same frame
    other = read_frames(video, [20])[20]
    assert np.abs(jpeg.astype(int) - other.astype(int)).mean() > 10
    assert client.get(f"/api/procedures/{procedure['id']}/frames/80.jpg").status_code == 404
    assert client.get(f"/api/procedures/{procedure['id']}/frames/30.jpg", params={"width": 64}).status_code == 200


def test_layer_1_writes_the_frame_pack_the_frames_are_served_from(client, procedure):
    from app.core.config import get_settings
    from app.core.db import session_scope
    from app.media.frame_pack import is_complete, pack_folder, packed_frame
    from app.models import Procedure
    from app.services.artifacts import frame_cache
    from app.stores.database import DatabaseStore

    settings = get_settings()
    with session_scope(write=False) as session:
        cache = frame_cache(settings, session.get(Procedure, procedure["id"]))
    folder = pack_folder(cache)
    assert is_complete(folder)
    for index in (0, 33, 79):
        response = client.get(f"/api/procedures/{procedure['id']}/frames/{index}.jpg")
        assert response.status_code == 200 and response.content == packed_frame(folder, index, 1)
        assert response.headers["x-frame-source"] == "pack"
    assert not (cache / "w0").exists()  # nothing was decoded on request
    with DatabaseStore(settings, procedure["id"]).frame_pack() as writer:
        assert writer is None  # a second Layer 1 run leaves the complete pack alone
    off = settings.model_copy(update={"frame_pack": False})
    (folder / "frames.done").unlink()
    with DatabaseStore(off, procedure["id"]).frame_pack() as writer:
        assert writer is None


def test_no_topology_yet_is_404(client):
    assert client.get("/api/procedures/999999/topology").status_code == 404
