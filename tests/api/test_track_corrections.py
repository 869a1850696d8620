"""Track corrections through the API, as the procedure page makes them: a keyframe re-propagates the
track and keeps its id; accept, delete, end, split, join and undo; bad input is a 422 naming the
problem; a reviewer reads but may not correct; the CSRF token is needed."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlmodel import select

from app.core.db import session_scope
from app.models import AuditEvent
from app.pipeline.record import validate_record
from tests.utils.users import login, new_user
from tests.utils.videos import blob_box, write_blob_video


@pytest.fixture
def tracked(client, tmp_path):
    """One 30-frame procedure, one prompt at frame 6, tracked (Layers 3 and 4 done)."""
    video = write_blob_video(tmp_path / "blob.mp4", frames=30)
    pid = client.post("/api/procedures", params={"filename": "blob.mp4"}, content=video.read_bytes()
                      ).json()["procedure"]["id"]
    assert client.post(f"/api/procedures/{pid}/prompts", json={"frame": 6, "box": blob_box(6)}).status_code == 201
    assert client.post(f"/api/procedures/{pid}/tracking", json={}).json()["status"] == "done"
    track = client.get(f"/api/procedures/{pid}/tracks").json()[0]
    return pid, track["id"]


def _frames(client, track_id):
    detail = client.get(f"/api/tracks/{track_id}").json()
    return detail, dict(zip(detail["frames"]["frame"], detail["frames"]["box"], strict=True))


def test_a_keyframe_re_propagates_the_track_and_keeps_its_id(client, tracked):
    pid, tid = tracked
    before, boxes = _frames(client, tid)
    moved = [v + 6 for v in blob_box(20)]
    answer = client.post(f"/api/tracks/{tid}/keyframes", json={"frame": 20, "box": moved})
    assert answer.status_code == 202, answer.text
    correction = answer.json()
    assert correction["status"] == "done", correction["message"]
    assert correction["action"] == "keyframe" and correction["tracks"] == [tid] and correction["user"]
    after, new = _frames(client, tid)
    assert after["id"] == tid and after["corrections"] == 1 and after["corrected_at"]
    assert new[20] == pytest.approx(moved, abs=0.01)
    assert new[6] == pytest.approx(boxes[6], abs=0.01)  # the prompt's frame stays the prompt's
    assert any(new[f] != boxes[f] for f in range(7, 20))
    keys = client.get(f"/api/tracks/{tid}/keyframes").json()
    assert [(k["frame"], k["kind"]) for k in keys] == [(20, "drawn")]
    jobs = [j for j in client.get(f"/api/procedures/{pid}/jobs").json()["data"] if j["stage"] in
            ("tracking.correct", "local3d", "identity")]
    assert [j["stage"] for j in jobs][-3:] == ["tracking.correct", "local3d", "identity"]
    assert all(j["status"] == "done" for j in jobs), [(j["stage"], j["error"]) for j in jobs]
    with session_scope(write=False) as session:
        event = session.exec(select(AuditEvent).where(AuditEvent.action == "track_correct")).all()[-1]
    assert event.target_id == tid and event.detail["correction"] == correction["id"] and event.user_id

    record = client.get(f"/api/procedures/{pid}/record", params={"images": "none"}).json()
    assert validate_record(record) == []
    entry = next(t for les in record["lesions"] for t in les["tracks"] if t["track_id"] == tid)
    assert [(k["frame"], k["kind"], k["author"]) for k in entry["keyframes"]] == [(20, "drawn", correction["user"])]
    assert entry["keyframes"][0]["box"] == pytest.approx(moved) and entry["keyframes"][0]["time"].endswith("Z")
    origins = [(o["first"], o["last"], o["origin"]) for o in entry["frame_origins"]]
    assert (6, 6, "prompt") in origins and (20, 20, "keyframe") in origins
    assert {o for _, _, o in origins} <= {"prompt", "keyframe", "propagated", "interpolated"}
    assert sum(last - first + 1 for first, last, _ in origins) == entry["tracked_frames"]

    undo = client.post(f"/api/tracks/{tid}/undo").json()
    assert undo["status"] == "done", undo["message"]
    assert undo["params"]["of"] == correction["id"]
    restored, back = _frames(client, tid)
    assert back == boxes and restored["id"] == tid
    assert client.get(f"/api/tracks/{tid}/keyframes").json() == []
    listed = client.get(f"/api/procedures/{pid}/corrections").json()
    assert [(c["id"], c["action"], c["undone_by"]) for c in listed] == [
        (correction["id"], "keyframe", undo["id"]), (undo["id"], "undo", None)]
    assert client.post(f"/api/tracks/{tid}/undo").status_code == 409  # nothing left to undo


def test_accept_delete_end_and_split(client, tracked):
    pid, tid = tracked
    detail, boxes = _frames(client, tid)
    last = detail["last_frame"]
    assert client.post(f"/api/tracks/{tid}/accept", json={"frame": 12}).json()["status"] == "done"
    assert [k["kind"] for k in client.get(f"/api/tracks/{tid}/keyframes").json()] == ["accepted"]
    assert client.delete(f"/api/tracks/{tid}/keyframes/12").json()["status"] == "done"
    assert client.get(f"/api/tracks/{tid}/keyframes").json() == []
    assert client.delete(f"/api/tracks/{tid}/keyframes/12").status_code == 404

    ended = client.post(f"/api/tracks/{tid}/end", json={"frame": 20}).json()
    assert ended.get("status") == "done", ended
    detail, _ = _frames(client, tid)
    assert detail["last_frame"] == 20 and max(detail["frames"]["frame"]) == 20
    assert detail["ended"]["forward"] == "physician"
    assert client.post(f"/api/tracks/{tid}/undo").json()["status"] == "done"
    assert _frames(client, tid)[0]["last_frame"] == last

    split = client.post(f"/api/tracks/{tid}/split", json={"frame": 15}).json()
    assert split["status"] == "done", split["message"]
    assert split["tracks"][0] == tid and len(split["tracks"]) == 2
    other = split["tracks"][1]
    first, _ = _frames(client, tid)
    second, _ = _frames(client, other)
    assert first["last_frame"] == 14 and second["first_frame"] == 15 and second["prompt_id"] is None
    assert [k["kind"] for k in client.get(f"/api/tracks/{other}/keyframes").json()] == ["split"]
    assert validate_record(client.get(f"/api/procedures/{pid}/record", params={"images": "none"}).json()) == []
    joined = client.post(f"/api/tracks/{other}/join", json={"track_id": tid}).json()
    assert joined["status"] == "done", joined["message"]
    assert joined["tracks"] == [tid] and client.get(f"/api/tracks/{other}").status_code == 404
    assert _frames(client, tid)[0]["last_frame"] == last
    undo = client.post(f"/api/tracks/{tid}/undo").json()  # the join: both tracks come back
    assert undo["status"] == "done" and sorted(undo["tracks"]) == sorted([tid, other])
    assert _frames(client, other)[0]["first_frame"] == 15


def test_bad_input_is_refused_with_the_reason(client, tracked, tmp_path):
    pid, tid = tracked
    detail, _ = _frames(client, tid)
    cases = [
        ("keyframes", {"frame": 500, "box": blob_box(6)}, "outside the video"),
        ("keyframes", {"frame": 10, "box": [100, 10, 400, 50]}, "past the frame width"),
        ("keyframes", {"frame": 10, "box": [60, 60, 20, 20]}, "box"),
        ("end", {"frame": 40}, "outside the video"),
        ("split", {"frame": detail["first_frame"]}, "both parts"),
        ("join", {"track_id": tid}, "itself"),
    ]
    for path, body, words in cases:
        answer = client.post(f"/api/tracks/{tid}/{path}", json=body)
        assert answer.status_code == 422 and words in str(answer.json()["detail"]), (path, body, answer.text)
    assert client.post(f"/api/tracks/{tid}/end", json={"frame": 5, "direction": "sideways"}).status_code == 422
    assert client.post(f"/api/tracks/{tid}/keyframes", json={"frame": True, "box": [1, 1, 5, 5]}).status_code == 422
    # a second prompt on the same appearance: its track overlaps the first, which a join refuses
    assert client.post(f"/api/procedures/{pid}/prompts", json={"frame": 10, "box": blob_box(10)}).status_code == 201
    client.post(f"/api/procedures/{pid}/tracking", json={})
    twin = next(t["id"] for t in client.get(f"/api/procedures/{pid}/tracks").json() if t["id"] != tid)
    answer = client.post(f"/api/tracks/{tid}/join", json={"track_id": twin})
    assert answer.status_code == 422 and "overlap" in answer.json()["detail"]
    # a track of another procedure
    video = write_blob_video(tmp_path / "other.mp4", frames=30)
    other_pid = client.post("/api/procedures", params={"filename": "other.mp4"}, content=video.read_bytes()
                            ).json()["procedure"]["id"]
    client.post(f"/api/procedures/{other_pid}/prompts", json={"frame": 6, "box": blob_box(6)})
    client.post(f"/api/procedures/{other_pid}/tracking", json={})
    foreign = client.get(f"/api/procedures/{other_pid}/tracks").json()[0]["id"]
    answer = client.post(f"/api/tracks/{tid}/join", json={"track_id": foreign})
    assert answer.status_code == 422 and "another procedure" in answer.json()["detail"]
    assert client.post("/api/tracks/999999/keyframes", json={"frame": 1, "box": [1, 1, 5, 5]}).status_code == 404
    assert client.get(f"/api/procedures/{pid}/corrections").json() == []  # nothing refused was queued


def test_a_frame_outside_the_track_is_refused(client, seen_twice):
    first = min(client.get(f"/api/procedures/{seen_twice}/tracks").json(), key=lambda t: t["first_frame"])
    answer = client.post(f"/api/tracks/{first['id']}/keyframes", json={"frame": 30, "box": blob_box(30)})
    assert answer.status_code == 422 and f"outside track {first['id']}" in answer.json()["detail"]


def test_a_reviewer_reads_but_may_not_correct_and_csrf_applies(app, client, tracked):
    pid, tid = tracked
    with TestClient(app) as reviewer:
        login(reviewer, new_user("reviewer"))
        assert reviewer.post(f"/api/tracks/{tid}/keyframes", json={"frame": 10, "box": blob_box(10)}
                             ).status_code == 403
        assert reviewer.post(f"/api/tracks/{tid}/undo").status_code == 403
        assert reviewer.get(f"/api/tracks/{tid}/keyframes").status_code == 200
        assert reviewer.get(f"/api/procedures/{pid}/corrections").status_code == 200
    token = client.headers.pop("X-CSRF-Token")
    assert client.post(f"/api/tracks/{tid}/keyframes", json={"frame": 10, "box": blob_box(10)}).status_code == 403
    client.headers["X-CSRF-Token"] = token
    assert client.get(f"/api/procedures/{pid}/corrections").json() == []


def test_a_correction_asked_for_while_one_runs_waits_for_it_and_both_apply_in_order(app, client, tracked):
    """Physician A's keyframe is being applied by a job when physician B asks for another on the same
    track: B's is queued (not lost, not run beside A's); when A's job goes on it applies A's, then B's,
    and both see that order in the procedure's corrections."""
    from app.models import Job, TrackCorrection
    from app.workers.runner import execute_job

    pid, tid = tracked
    me = client.get("/api/me").json()["user"]
    with session_scope() as session:
        job = Job(procedure_id=pid, stage="tracking.correct", status="running", params={})
        session.add(job)
        session.flush()
        running = TrackCorrection(procedure_id=pid, track_id=tid, action="keyframe", frame=12,
                                  box=[v + 4 for v in blob_box(12)], status="running", job_id=job.id,
                                  user_id=me["id"])
        session.add(running)
        session.flush()
        job_id, first_id = job.id, running.id
    with TestClient(app) as colleague:
        login(colleague, new_user("physician"))
        second = colleague.post(f"/api/tracks/{tid}/keyframes", json={"frame": 20, "box": blob_box(20)}).json()
    assert second["status"] == "pending" and second["id"] > first_id
    with session_scope() as session:  # A's job goes on (as the worker running it would)
        session.get(Job, job_id).status = "queued"
    execute_job(job_id)
    listed = client.get(f"/api/procedures/{pid}/corrections").json()
    assert [(c["id"], c["status"]) for c in listed] == [(first_id, "done"), (second["id"], "done")]
    assert listed[0]["user"] != listed[1]["user"]
    assert [k["frame"] for k in client.get(f"/api/tracks/{tid}/keyframes").json()] == [12, 20]
    _, boxes = _frames(client, tid)
    assert boxes[12] == pytest.approx([v + 4 for v in blob_box(12)], abs=0.01)
