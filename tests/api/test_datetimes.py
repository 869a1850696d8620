"""Every time an answer or the lesion record carries says it is UTC (…Z): without a zone a browser's
Date() reads it as local time, and a physician abroad (or any reader off UTC) saw job, upload and
decision times hours off. Holds on SQLite and PostgreSQL alike (LESIONMAP_TEST_DATABASE_URL)."""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta

from fastapi.testclient import TestClient

from app.pipeline.record import validate_record
from tests.utils.users import login, new_user

ISO = re.compile(r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}")


def _times(value, where: str = "") -> dict[str, str]:
    """Every string of the answer that reads as a date and time, by where it is."""
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in _times(item, f"{where}/{key}").items()}
    if isinstance(value, list):
        return {k: v for i, item in enumerate(value) for k, v in _times(item, f"{where}/{i}").items()}
    return {where: value} if isinstance(value, str) and ISO.match(value) else {}


def _check(times: dict[str, str], since: datetime) -> None:
    assert times
    for where, text in times.items():
        assert text.endswith("Z"), f"{where}: {text} has no zone"
        at = datetime.fromisoformat(text)
        # UTC, not a local time labelled UTC: within the test's own span.
        assert since - timedelta(minutes=1) <= at <= datetime.now(UTC) + timedelta(minutes=1), (where, text)


def test_every_answer_writes_its_times_in_utc_with_the_zone(app, client, seen_twice):
    since = datetime.now(UTC) - timedelta(minutes=30)  # the fixture's procedure was made before this line
    pid = seen_twice
    [pair] = client.get(f"/api/procedures/{pid}/identity/pairs").json()
    decided = client.post(f"/api/procedures/{pid}/identity/decisions",
                          json={"a": pair["a"], "b": pair["b"], "action": "confirm"})
    assert decided.status_code == 201, decided.text
    answers = {path: client.get(path).json() for path in (
        "/api/procedures", f"/api/procedures/{pid}", f"/api/procedures/{pid}/jobs", f"/api/procedures/{pid}/prompts",
        f"/api/procedures/{pid}/tracks", f"/api/procedures/{pid}/topology", f"/api/procedures/{pid}/identity",
        f"/api/procedures/{pid}/lesions", f"/api/procedures/{pid}/identity/decisions")}
    answers["decided"] = decided.json()
    track = answers[f"/api/procedures/{pid}/tracks"][0]["id"]
    answers["local3d"] = client.get(f"/api/tracks/{track}/local3d").json()
    job = answers[f"/api/procedures/{pid}/jobs"]["data"][0]
    answers["job"] = client.get(f"/api/jobs/{job['id']}").json()
    times = {f"{path}{where}": text for path, answer in answers.items() for where, text in _times(answer).items()}
    for kind in ("created_at", "started_at", "finished_at", "heartbeat_at", "/at", "/time"):
        assert any(where.endswith(kind) for where in times), f"no {kind} in the answers"
    _check(times, since)

    assert client.delete(f"/api/procedures/{pid}").status_code == 204
    with TestClient(app) as admin:
        login(admin, new_user("admin"))
        archive = {"archive": admin.get("/api/archive/procedures").json(),
                   "record": admin.get(f"/api/archive/procedures/{pid}").json(),
                   "audit": admin.get("/api/audit").json()}
    times = {f"{path}{where}": text for path, answer in archive.items() for where, text in _times(answer).items()}
    assert any(where.endswith("/deleted_at") for where in times) and any(where.startswith("audit") for where in times)
    _check(times, since)


def test_the_record_writes_its_times_in_utc_with_the_zone(client, seen_twice):
    since = datetime.now(UTC) - timedelta(minutes=30)
    pid = seen_twice
    [pair] = client.get(f"/api/procedures/{pid}/identity/pairs").json()
    client.post(f"/api/procedures/{pid}/identity/decisions", json={"a": pair["a"], "b": pair["b"], "action": "reject"})
    record = client.get(f"/api/procedures/{pid}/record", params={"images": "none"}).json()
    assert validate_record(record) == []
    times = _times(record)
    provenance = record["provenance"]
    assert {f"/provenance/{k}" for k in ("created_at", "started_at")} <= set(times)
    assert provenance["stage_times"]["tracking"]["finished"] and record["decisions"][0]["time"]
    _check({k: v for k, v in times.items() if not k.startswith("/provenance/config")}, since)

    # The schema says so: a time without a zone (a reader would take it for local time) or in another
    # zone is refused.
    for where, bad in (("created_at", "2026-12-17T01:02:03"), ("created_at", "2026-12-17T03:02:03+02:00"),
                       ("started_at", "2026-12-17T01:02:03.5"),
                       ("stage_times", {"tracking": {"started": "2026-12-17T01:02:03", "finished": None}})):
        broken = {**record, "provenance": {**provenance, where: bad}}
        assert any(problem.startswith(f"provenance/{where}") for problem in validate_record(broken)), (where, bad)
    broken = {**record, "decisions": [{**record["decisions"][0], "time": "2026-12-17 01:02:03"}]}
    assert any(problem.startswith("decisions/0/time") for problem in validate_record(broken))
