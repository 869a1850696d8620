"""Decisions stay honest when a track is corrected: a decision on a pair whose track a physician
corrected (same id, frames changed) stays in force on that pair, is never moved to another pair, and
is shown as "track changed since decided" in the log and the review queue. A track re-run by tracking
(a new id) still makes it stale."""

from __future__ import annotations


def _keys(client, pid):
    pair = client.get(f"/api/procedures/{pid}/identity/pairs").json()[0]
    return pair


def test_a_decision_on_a_corrected_track_is_kept_and_flagged_not_moved(client, seen_twice):
    pid = seen_twice
    pair = _keys(client, pid)
    a, b = pair["a"], pair["b"]
    url = f"/api/procedures/{pid}/identity/decisions"
    assert client.post(url, json={"a": a, "b": b, "action": "reject", "a_key": pair["a_key"],
                                  "b_key": pair["b_key"]}).status_code == 201
    track = client.get(f"/api/tracks/{a}").json()
    cut = track["first_frame"] + 4
    # End and split the first track: its span (and so its key) changes, its id stays.
    assert client.post(f"/api/tracks/{a}/end", json={"frame": track["last_frame"] - 2}).json()["status"] == "done"
    split = client.post(f"/api/tracks/{a}/split", json={"frame": cut}).json()
    assert split["status"] == "done", split["message"]
    new = next(i for i in split["tracks"] if i != a)

    log = client.get(url).json()
    assert [(d["a"], d["b"], d["action"], d["stale"], d["track_changed"]) for d in log] == [
        (a, b, "reject", False, True)]
    lesions = client.get(f"/api/procedures/{pid}/lesions").json()
    assert not any({a, b} <= set(les["tracks"]) for les in lesions)  # the rejection still applies
    queue = client.get(f"/api/procedures/{pid}/identity/queue").json()
    assert [(d["a"], d["b"], d["action"]) for d in queue["changed"]] == [(a, b, "reject")]
    assert all(new not in (d["a"], d["b"]) for d in log + queue["changed"])
    record = client.get(f"/api/procedures/{pid}/record", params={"images": "none"}).json()
    assert [(d["a"], d["b"], d["stale"], d["track_changed"]) for d in record["decisions"]] == [(a, b, False, True)]

    # The physician looks again and decides anew: the pair is no longer "changed since decided".
    now = client.get(f"/api/procedures/{pid}/identity/pairs").json()
    fresh = next(p for p in now if (p["a"], p["b"]) == (a, b))
    assert client.post(url, json={"a": a, "b": b, "action": "reject", "a_key": fresh["a_key"],
                                  "b_key": fresh["b_key"]}).status_code == 201
    assert client.get(f"/api/procedures/{pid}/identity/queue").json()["changed"] == []


def test_a_re_tracked_track_still_makes_the_decision_stale(client, seen_twice):
    pid = seen_twice
    pair = _keys(client, pid)
    url = f"/api/procedures/{pid}/identity/decisions"
    client.post(url, json={"a": pair["a"], "b": pair["b"], "action": "confirm", "a_key": pair["a_key"],
                           "b_key": pair["b_key"]})
    prompts = [p["id"] for p in client.get(f"/api/procedures/{pid}/prompts").json()]
    assert client.post(f"/api/procedures/{pid}/tracking", json={"prompt_ids": prompts}).json()["status"] == "done"
    log = client.get(url).json()
    assert [(d["stale"], d["track_changed"]) for d in log] == [(True, False)]
