"""Layer 4 through the API: a lesion seen twice gives two tracks, their pair is scored, and the
physician's confirm / reject / undo move the lesions, with who and when kept."""

from __future__ import annotations

import pytest

from tests.utils.users import login, new_user
from tests.utils.videos import blob_box


@pytest.fixture
def procedure(seen_twice):
    return seen_twice


def test_pair_is_scored_with_components(client, procedure):
    tracks = client.get(f"/api/procedures/{procedure}/tracks").json()
    assert len(tracks) == 2
    assert max(t["last_frame"] for t in tracks if t["first_frame"] < 14) < 22  # the masklet ended
    pairs = client.get(f"/api/procedures/{procedure}/identity/pairs").json()
    assert len(pairs) == 1
    pair = pairs[0]
    assert 0 <= pair["score"] <= 1 and pair["proposal"] in ("auto-merge", "review", "reject")
    assert set(pair["components"]) >= {"appearance", "node", "temporal"}
    assert pair["gap_frames"] > 0 and pair["evidence"]["a"]["outline"].endswith(".jpg")
    outline = client.get(pair["evidence"]["a"]["outline"])
    assert outline.status_code == 200 and outline.headers["content-type"] == "image/jpeg"
    summary = client.get(f"/api/procedures/{procedure}/identity").json()
    assert summary["scored"] and summary["counts"]["pairs"] == 1
    assert summary["params"]["merge_threshold"] == 0.5


def test_confirm_reject_undo(client, procedure):
    a, b = sorted(t["id"] for t in client.get(f"/api/procedures/{procedure}/tracks").json())
    url = f"/api/procedures/{procedure}/identity/decisions"
    confirmed = client.post(url, json={"a": b, "b": a, "action": "confirm", "note": "same stalk"})
    assert confirmed.status_code == 201
    assert [sorted(les["tracks"]) for les in confirmed.json()["lesions"]] == [[a, b]]
    assert confirmed.json()["lesions"][0]["lesion_id"] == a
    undone = client.post(url, json={"a": a, "b": b, "action": "undo"}).json()
    rejected = client.post(url, json={"a": a, "b": b, "action": "reject"}).json()
    assert sorted(len(les["tracks"]) for les in rejected["lesions"]) == [1, 1]
    assert rejected["counts"]["decided"] == 1
    log = client.get(url).json()
    assert [d["action"] for d in log] == ["confirm", "undo", "reject"]
    assert log[0]["note"] == "same stalk" and log[0]["user"].startswith("physician-")
    assert undone["counts"]["decided"] == 0
    assert client.post(url, json={"a": a, "b": 999999, "action": "confirm"}).status_code == 404
    assert client.post(url, json={"a": a, "b": a, "action": "confirm"}).status_code == 422


def test_reviewer_cannot_decide(app, client, procedure):
    from fastapi.testclient import TestClient

    a, b = sorted(t["id"] for t in client.get(f"/api/procedures/{procedure}/tracks").json())
    with TestClient(app) as reviewer:
        login(reviewer, new_user("reviewer"))
        response = reviewer.post(f"/api/procedures/{procedure}/identity/decisions",
                                 json={"a": a, "b": b, "action": "confirm"})
        assert response.status_code == 403
        assert reviewer.get(f"/api/procedures/{procedure}/lesions").status_code == 200


def test_record_export_validates_and_keeps_decisions(client, procedure, tmp_path):
    import json

    from app.cli import main
    from app.pipeline.record import validate_record

    a, b = sorted(t["id"] for t in client.get(f"/api/procedures/{procedure}/tracks").json())
    client.post(f"/api/procedures/{procedure}/identity/decisions", json={"a": a, "b": b, "action": "confirm"})
    record = client.get(f"/api/procedures/{procedure}/record").json()
    assert validate_record(record) == []
    assert record["schema"] == "lesionmap.record/1"
    assert [sorted(t["track_id"] for t in les["tracks"]) for les in record["lesions"]] == [[a, b]]
    lesion = record["lesions"][0]
    assert [d["action"] for d in lesion["decisions"]] == ["confirm"] and lesion["decisions"][0]["user"]
    assert lesion["tracks"][0]["local3d"]["scale"] == "relative"
    assert lesion["tracks"][0]["representative_image"].endswith(".jpg")
    assert record["topology"]["variant_table"][0]["variant"] == "entry_tp050"
    assert record["provenance"]["engines"]["tracker"]["name"] == "nanotrack"  # the default tracker
    download = client.get(f"/api/procedures/{procedure}/record", params={"download": True, "images": "none"})
    assert "attachment" in download.headers["content-disposition"]
    out = tmp_path / "record.json"
    assert main(["export", str(procedure), "--out", str(out)]) == 0
    exported = json.loads(out.read_text())
    assert exported["lesions"][0]["tracks"][0]["representative_image"].startswith("data:image/jpeg;base64,")
    assert validate_record(exported) == []
    broken = dict(record, schema="other")
    assert validate_record(broken)

    from sqlmodel import select

    from app.core.db import session_scope
    from app.models import AuditEvent
    with session_scope(write=False) as session:
        via = [e.detail.get("via") for e in session.exec(select(AuditEvent).where(
            AuditEvent.action == "export_record", AuditEvent.target_id == procedure)).all()]
    assert via.count("cli") == 1 and len(via) == 3  # the two API exports and the CLI one
    assert client.delete(f"/api/procedures/{procedure}").status_code == 204
    assert main(["export", str(procedure), "--out", str(out)]) == 2  # a usage error, with the message


def test_a_decision_stays_with_the_tracks_the_physician_saw(client, procedure):
    """Confirm a pair, delete its prompts, track two new boxes: the decision must not move to the new
    tracks (with reused ids it showed them merged and credited the physician); it is stale in the log."""
    url = f"/api/procedures/{procedure}/identity/decisions"
    [pair] = client.get(f"/api/procedures/{procedure}/identity/pairs").json()
    assert pair["a_key"].startswith(f"{pair['a']}:") and pair["b_key"].startswith(f"{pair['b']}:")
    body = {"a": pair["a"], "b": pair["b"], "a_key": pair["a_key"], "b_key": pair["b_key"], "action": "confirm"}
    assert client.post(url, json=body).status_code == 201
    assert len(client.get(f"/api/procedures/{procedure}/lesions").json()) == 1

    for prompt in client.get(f"/api/procedures/{procedure}/prompts").json():
        assert client.delete(f"/api/prompts/{prompt['id']}").status_code == 204
    for frame in (6, 28):
        client.post(f"/api/procedures/{procedure}/prompts", json={"frame": frame, "box": blob_box(frame)})
    assert client.post(f"/api/procedures/{procedure}/tracking", json={}).json()["status"] == "done"
    new_ids = sorted(t["id"] for t in client.get(f"/api/procedures/{procedure}/tracks").json())
    assert not set(new_ids) & {pair["a"], pair["b"]}

    [log] = client.get(url).json()
    assert log["stale"] and log["a_key"] == pair["a_key"]
    lesions = client.get(f"/api/procedures/{procedure}/lesions").json()
    merged_by_physician = [les for les in lesions if any(e.get("source") == "physician" for e in les["edges"])]
    assert merged_by_physician == []
    record = client.get(f"/api/procedures/{procedure}/record", params={"images": "none"}).json()
    assert record["decisions"][0]["stale"] is True
    assert all(les["decisions"] == [] for les in record["lesions"])

    # A decision sent with keys the page showed before the re-run is refused, not re-bound.
    stale_body = {**body, "a": new_ids[0], "b": new_ids[1]}
    refused = client.post(url, json=stale_body)
    assert refused.status_code == 409 and "reload" in refused.json()["detail"]


def test_decisions_from_four_clients_at_once_are_all_stored(app, procedure):
    from concurrent.futures import ThreadPoolExecutor

    from fastapi.testclient import TestClient

    url = f"/api/procedures/{procedure}/identity/decisions"
    clients = [TestClient(app) for _ in range(4)]
    for c in clients:
        c.__enter__()
        login(c, new_user("physician"))
    [pair] = clients[0].get(f"/api/procedures/{procedure}/identity/pairs").json()
    body = {k: pair[k] for k in ("a", "b", "a_key", "b_key")}

    def send(c: TestClient) -> list[int]:
        return [c.post(url, json={**body, "action": ("confirm", "undo")[i % 2], "note": f"n{i}"}).status_code
                for i in range(25)]

    try:
        with ThreadPoolExecutor(4) as pool:
            codes = [code for batch in pool.map(send, clients) for code in batch]
        log = clients[0].get(url).json()
    finally:
        for c in clients:
            c.__exit__(None, None, None)
    assert codes == [201] * 100
    assert len(log) == 100 and len({d["id"] for d in log}) == 100
    print(f"decisions sent 100, stored {len(log)}")


def test_queue_serves_a_review_pair_with_its_track_keys(client, procedure):
    """GET .../identity/queue with a pair in it (it answered 500: the item's tracks were read from the
    queue item instead of its pair)."""
    from sqlmodel import select

    from app.core.db import session_scope
    from app.models import IdentityPair

    with session_scope() as session:  # whatever the stored score proposed, the physician is asked now
        pair = session.exec(select(IdentityPair).where(IdentityPair.procedure_id == procedure)).one()
        pair.proposal, pair.reason = "review", "between the thresholds"
        session.add(pair)
    a, b = pair.a, pair.b
    answer = client.get(f"/api/procedures/{procedure}/identity/queue")
    assert answer.status_code == 200
    body = answer.json()
    assert body["count"] == 1 and (body["data"][0]["a"], body["data"][0]["b"]) == (a, b)
    assert body["data"][0]["a_key"].startswith(f"{a}:") and body["data"][0]["b_key"].startswith(f"{b}:")
