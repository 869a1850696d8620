"""Patients through the API: a pseudonymous key links procedures (stored only as a keyed hash, never
answered back, never in a URL, a log or the audit), unlinking, who may do it, CSRF, the link job and a
cross-procedure decision, and the patient record export."""

from __future__ import annotations

import json
import logging

import pytest
from fastapi.testclient import TestClient
from sqlmodel import select

from app.core.db import session_scope
from app.models import AuditEvent, CrossDecision, Patient, PatientProcedure
from app.services.cross_exam import validate_patient_record
from tests.utils.examinations import prompts, two_examinations
from tests.utils.users import login, new_user

KEY = "MRN-0042-Ünïcode"


def _link(client, pid: int, key: str = KEY):
    return client.post(f"/api/procedures/{pid}/patient", json={"patient_key": key})


def _everything_said(*responses) -> str:
    return "\n".join(r.text for r in responses) + "\n".join(str(r.url) for r in responses)


def _audit_text() -> str:
    with session_scope(write=False) as session:
        return json.dumps([[e.action, e.detail] for e in session.exec(select(AuditEvent)).all()], default=str)


def test_a_key_groups_procedures_and_is_kept_only_as_a_keyed_hash(client, procedure, tmp_path, caplog):
    from tests.utils.videos import write_blob_video

    video = write_blob_video(tmp_path / "second.mp4", frames=30)
    second = client.post("/api/procedures", params={"filename": "second.mp4"}, content=video.read_bytes()
                         ).json()["procedure"]["id"]
    caplog.set_level(logging.DEBUG)
    first = _link(client, procedure["id"])
    assert first.status_code == 200, first.text
    assert first.json()["new_patient"] is True
    # the same key, spaced and cased otherwise, is the same patient
    again = _link(client, second, "  mrn-0042-ÜNÏCODE ")
    assert again.status_code == 200 and again.json() == {
        "patient_id": first.json()["patient_id"], "new_patient": False, "procedures": [procedure["id"], second]}
    patient_id = first.json()["patient_id"]
    read = client.get(f"/api/patients/{patient_id}")
    assert [p["id"] for p in read.json()["procedures"]] == [procedure["id"], second]
    assert client.get(f"/api/procedures/{second}/patient").json() == {"patient_id": patient_id}
    record = client.get(f"/api/patients/{patient_id}/record")
    assert record.status_code == 200 and validate_patient_record(record.json()) == []

    said = _everything_said(first, again, read, record)
    for form in (KEY, KEY.upper(), "mrn-0042"):
        assert form.lower() not in said.lower()
        assert form.lower() not in caplog.text.lower()
        assert form.lower() not in _audit_text().lower()
    with session_scope(write=False) as session:
        patient = session.get(Patient, patient_id)
        assert len(patient.key_hash) == 64 and KEY.lower() not in patient.key_hash.lower()
        events = session.exec(select(AuditEvent).where(AuditEvent.action == "patient_link")).all()
        assert {e.target_id for e in events} >= {procedure["id"], second}
        assert all(e.detail["patient_id"] == patient_id for e in events if e.target_id in (procedure["id"], second))
    assert client.get(f"/api/patients/{patient_id}/record").status_code == 200
    with session_scope(write=False) as session:
        assert session.exec(select(AuditEvent).where(AuditEvent.action == "export_patient_record",
                                                     AuditEvent.target_id == patient_id)).first() is not None


def test_no_route_takes_the_key_in_its_url(client):
    spec = client.get("/openapi.json").json()
    for path, ops in spec["paths"].items():
        assert "patient_key" not in path.lower()
        for op in ops.values():
            assert not [p for p in op.get("parameters", []) if "patient" in p["name"].lower()
                        and p["name"] != "patient_id"], path
    link = spec["paths"]["/api/procedures/{procedure_id}/patient"]["post"]
    assert [p["name"] for p in link["parameters"]] == ["procedure_id"] and "content" in link["requestBody"]


@pytest.mark.parametrize("bad", [12345678, "", "   ", "x" * 200, ["MRN-777"], {"id": "MRN-777"}])
def test_a_bad_key_is_refused_without_quoting_it(client, procedure, bad):
    response = _link(client, procedure["id"], bad)
    assert response.status_code == 422
    assert "12345678" not in response.text and "MRN-777" not in response.text and "x" * 50 not in response.text
    bare = client.post(f"/api/procedures/{procedure['id']}/patient", content=b'"MRN-777"',
                       headers={"content-type": "application/json"})
    assert bare.status_code == 422 and "MRN-777" not in bare.text


def test_unlink_is_audited_and_needs_a_physician(app, client, procedure):
    patient_id = _link(client, procedure["id"]).json()["patient_id"]
    with TestClient(app) as reviewer:
        login(reviewer, new_user("reviewer"))
        assert _link(reviewer, procedure["id"]).status_code == 403
        assert reviewer.delete(f"/api/procedures/{procedure['id']}/patient").status_code == 403
        assert reviewer.get(f"/api/patients/{patient_id}").status_code == 200
    csrf = client.headers.pop("X-CSRF-Token")
    assert client.delete(f"/api/procedures/{procedure['id']}/patient").status_code == 403
    assert _link(client, procedure["id"]).status_code == 403
    client.headers["X-CSRF-Token"] = csrf
    assert client.delete(f"/api/procedures/{procedure['id']}/patient").json() == {"patient_id": patient_id}
    assert client.get(f"/api/procedures/{procedure['id']}/patient").json() == {"patient_id": None}
    assert client.delete(f"/api/procedures/{procedure['id']}/patient").status_code == 404
    with session_scope(write=False) as session:
        assert session.exec(select(PatientProcedure).where(PatientProcedure.procedure_id == procedure["id"])
                            ).first() is None
        assert session.exec(select(AuditEvent).where(AuditEvent.action == "patient_unlink",
                                                     AuditEvent.target_id == procedure["id"])).first() is not None


def test_anonymous_gets_nothing(anon, procedure):
    assert anon.get("/api/patients/1").status_code == 401
    assert anon.post(f"/api/procedures/{procedure['id']}/patient", json={"patient_key": KEY}).status_code in (401, 403)


def _examination(client, truth, name: str) -> int:
    pid = client.post("/api/procedures", params={"filename": f"{name}.mp4"}, content=truth.video_path.read_bytes()
                      ).json()["procedure"]["id"]
    for frame, box in prompts(truth):
        assert client.post(f"/api/procedures/{pid}/prompts", json={"frame": frame, "box": box}).status_code == 201
    assert client.post(f"/api/procedures/{pid}/tracking", json={}).json()["status"] == "done"
    return pid


@pytest.mark.slow  # two app.synth examinations through every layer, ~1 min
def test_linking_two_examinations_a_decision_and_the_record(client, tmp_path):
    a, b = two_examinations(tmp_path)
    earlier, later = _examination(client, a, "earlier"), _examination(client, b, "later")
    before = {pid: client.get(f"/api/procedures/{pid}/record").json() for pid in (earlier, later)}
    patient_id = _link(client, earlier).json()["patient_id"]
    _link(client, later)
    assert client.get(f"/api/patients/{patient_id}/links/{earlier}/{later}").status_code == 404
    # only consecutive examinations of this patient are linked
    assert client.post(f"/api/patients/{patient_id}/links", json={"earlier_id": later, "later_id": earlier}
                       ).status_code == 422
    job = client.post(f"/api/patients/{patient_id}/links", json={"earlier_id": earlier, "later_id": later})
    assert job.status_code == 201, job.text
    done = client.get(f"/api/jobs/{job.json()['id']}").json()
    assert done["status"] == "done", done["error"]
    assert done["stage"] == "cross_exam" and done["progress"] == 1.0
    link = client.get(f"/api/patients/{patient_id}/links/{earlier}/{later}").json()
    assert link["matches"] and link["pairs"] and link["map_nodes"]
    pair = link["pairs"][0]
    decided = client.post(f"/api/patients/{patient_id}/decisions", json={
        "earlier_id": earlier, "later_id": later, "a": pair["a"], "b": pair["b"], "action": "reject"})
    assert decided.status_code == 201, decided.text
    assert decided.json()["decisions"][-1]["action"] == "reject"
    assert not [j for j in decided.json()["joins"] if (j["a"], j["b"]) == (pair["a"], pair["b"])]
    with TestClient(client.app) as reviewer:
        login(reviewer, new_user("reviewer"))
        assert reviewer.post(f"/api/patients/{patient_id}/decisions", json={
            "earlier_id": earlier, "later_id": later, "a": pair["a"], "b": pair["b"], "action": "confirm"}
        ).status_code == 403
    assert client.post(f"/api/patients/{patient_id}/decisions", json={
        "earlier_id": earlier, "later_id": later, "a": 999999, "b": pair["b"], "action": "confirm"}).status_code == 404
    with session_scope(write=False) as session:
        assert len(session.exec(select(CrossDecision)).all()) >= 1
        assert session.exec(select(AuditEvent).where(AuditEvent.action == "cross_reject")).first() is not None
    record = client.get(f"/api/patients/{patient_id}/record").json()
    assert validate_patient_record(record) == []
    assert record["links"][0]["linked"] and record["links"][0]["decisions"][0]["action"] == "reject"
    assert {s["procedure_id"] for les in record["lesions"] for s in les["sightings"]} == {earlier, later}
    # each procedure's own record is what it was before the patient existed
    for pid in (earlier, later):
        now = client.get(f"/api/procedures/{pid}/record").json()
        assert _without_times(now) == _without_times(before[pid])


def _without_times(record: dict) -> dict:
    """The record less the moment it was made."""
    return {**record, "provenance": {k: v for k, v in record["provenance"].items() if k != "created_at"}}


def test_the_command_line_exports_the_patient_record(client, procedure, tmp_path):
    from app.cli import main

    key = f"CLI-{procedure['id']}-{tmp_path.name}"   # a patient of its own: the suite shares one database
    patient_id = _link(client, procedure["id"], key).json()["patient_id"]
    out = tmp_path / "patient.json"
    assert main(["export-patient", str(patient_id), "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert validate_patient_record(record) == [] and record["patient"] == {"id": patient_id}
    assert [p["id"] for p in record["procedures"]] == [procedure["id"]]
    assert key.lower() not in out.read_text().lower()
    with session_scope(write=False) as session:
        via = [e.detail.get("via") for e in session.exec(select(AuditEvent).where(
            AuditEvent.action == "export_patient_record", AuditEvent.target_id == patient_id)).all()]
    assert via == ["cli"]
    assert main(["export-patient", "999999", "--out", str(out)]) == 2


def _upload(client, path, **complete):
    data = path.read_bytes()
    upload = client.post("/api/uploads", json={"filename": path.name, "size": len(data)}).json()
    put = client.put(f"/api/uploads/{upload['id']}", content=data,
                     headers={"Content-Range": f"bytes 0-{len(data) - 1}/{len(data)}"})
    assert put.status_code == 200, put.text
    return upload["id"], put


def test_the_key_given_at_upload_links_the_new_procedure(client, tmp_path, caplog):
    from tests.utils.videos import write_blob_video

    key = f"UPLOAD-{tmp_path.name}-Ünï"
    video = write_blob_video(tmp_path / "given.mp4", frames=30)
    caplog.set_level(logging.DEBUG)
    upload_id, put = _upload(client, video)
    # a bad key refuses the completion without quoting it, and the upload waits for a good one
    for bad in ("   ", "MRN-777" * 40, ["MRN-777"]):
        refused = client.post(f"/api/uploads/{upload_id}/complete", json={"patient_key": bad})
        assert refused.status_code == 422 and "MRN-777" not in refused.text, refused.text
    bare = client.post(f"/api/uploads/{upload_id}/complete", content=b'"MRN-777"',
                       headers={"content-type": "application/json"})
    assert bare.status_code == 422 and "MRN-777" not in bare.text
    done = client.post(f"/api/uploads/{upload_id}/complete", json={"patient_key": key})
    assert done.status_code == 201, done.text
    pid = done.json()["procedure"]["id"]
    patient_id = client.get(f"/api/procedures/{pid}/patient").json()["patient_id"]
    assert patient_id is not None
    # the same key later, spaced and cased otherwise, is the same patient
    other = _link(client, client.post("/api/procedures", params={"filename": "b.mp4"}, content=video.read_bytes()
                                      ).json()["procedure"]["id"], f" {key.lower()} ")
    assert other.json()["patient_id"] == patient_id and other.json()["new_patient"] is False
    said = _everything_said(put, done, other)
    for form in (key, "MRN-777"):
        assert form.lower() not in said.lower() and form.lower() not in caplog.text.lower()
        assert form.lower() not in _audit_text().lower()
    with session_scope(write=False) as session:
        assert session.exec(select(AuditEvent).where(AuditEvent.action == "patient_link",
                                                     AuditEvent.target_id == pid)).first() is not None
    # without a key the upload is as before: no patient
    plain_id, _ = _upload(client, video)
    plain = client.post(f"/api/uploads/{plain_id}/complete")
    assert plain.status_code == 201, plain.text
    assert client.get(f"/api/procedures/{plain.json()['procedure']['id']}/patient").json() == {"patient_id": None}


def test_the_generic_job_route_keeps_the_patient_rules(app, client, tmp_path):
    from tests.utils.videos import write_blob_video

    video = write_blob_video(tmp_path / "p.mp4", frames=30)
    a, b, c = (client.post("/api/procedures", params={"filename": f"{n}.mp4"}, content=video.read_bytes()
                           ).json()["procedure"]["id"] for n in "abc")

    def cross(later: int, earlier: int):
        return client.post(f"/api/procedures/{later}/jobs", json={"stage": "cross_exam", "params": {"earlier": earlier}})

    def cross_jobs(pid: int) -> list:
        return [j for j in client.get(f"/api/procedures/{pid}/jobs").json()["data"] if j["stage"] == "cross_exam"]

    # no patient at all
    refused = cross(b, a)
    assert refused.status_code == 422 and "no patient" in refused.json()["detail"], refused.text
    # two patients
    _link(client, a, f"GUARD-A-{tmp_path.name}")
    _link(client, b, f"GUARD-B-{tmp_path.name}")
    refused = cross(b, a)
    assert refused.status_code == 422 and "not consecutive examinations" in refused.json()["detail"], refused.text
    # one patient, but not consecutive (c lies between) or the wrong way round
    _link(client, a, f"GUARD-B-{tmp_path.name}")
    _link(client, c, f"GUARD-B-{tmp_path.name}")
    assert cross(c, a).status_code == 422 and cross(a, b).status_code == 422
    assert not any(cross_jobs(p) for p in (a, b, c))
    with TestClient(app) as reviewer:
        login(reviewer, new_user("reviewer"))
        assert reviewer.post(f"/api/procedures/{b}/jobs", json={"stage": "cross_exam", "params": {"earlier": a}}
                             ).status_code == 403
    started = cross(b, a)
    assert started.status_code == 201, started.text
    assert started.json()["stage"] == "cross_exam" and [j["id"] for j in cross_jobs(b)] == [started.json()["id"]]
    with session_scope(write=False) as session:
        event = session.exec(select(AuditEvent).where(AuditEvent.action == "enqueue", AuditEvent.target_id == b)
                             .order_by(AuditEvent.id.desc())).first()
        assert event.detail["stage"] == "cross_exam" and event.detail["patient_id"] is not None
