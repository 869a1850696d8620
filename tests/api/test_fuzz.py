"""Schemathesis over the OpenAPI document, in process against the ASGI app, logged in as an admin (a
physician's rights and the admin routes; session cookie + X-CSRF-Token), with every check it has but
the ones turned off below (each with its reason). Phases: the explicit examples, coverage (boundary
values, each constraint broken in turn, methods the path does not serve) and fuzzing, with positive
and negative data. It fails on a 5xx, an answer outside its declared schema or status codes, an
OPTIONS or other unserved method without a correct `Allow`, or schema-breaking data that is accepted.

Path ids are drawn half the time from a real procedure with prompts, tracks, a local cloud and identity
pairs, so that the routes get past their 404s; deletes run after everything else. Bounded by examples
per operation (LESIONMAP_FUZZ_EXAMPLES, default 30; deterministic, so every run sends the same cases);
runs on SQLite in `pytest -m slow` and on PostgreSQL in scripts/test-scaleout.sh."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from schemathesis.config import SchemathesisConfig
from schemathesis.python import asgi
from sqlmodel import delete

from app.core.db import session_scope
from app.models import LoginFailure, SightingProposal
from tests.utils.users import PASSWORD, new_user
from tests.utils.videos import blob_box, write_blob_video

EXAMPLES = int(os.environ.get("LESIONMAP_FUZZ_EXAMPLES", "30"))
# Ending or changing the fuzzer's own session would turn every later request into a 401.
SKIPPED = "^/api/(logout|me/password)$"
CHECKS_OFF = {
    # Schema-valid data is refused on purpose where the schema cannot say why: an id that names no
    # row (404), a frame past the procedure's end or a box outside its frame (422), a stage already
    # running (409), a body over its cap (413). The other checks still hold each of those answers to
    # its declared code and error model.
    "positive_data_acceptance": {"enabled": False},
    # Stateful checks that follow links between operations; the document declares no links, and the
    # seeded procedure (not the fuzzer's own creations) is what the ids come from.
    "use_after_free": {"enabled": False},
    "ensure_resource_availability": {"enabled": False},
    # Schema-breaking data is rejected with any of the codes schemathesis expects, and also with 413: an
    # over-long array (maxItems) can be over the body cap before it is parsed, and the cap answers first.
    "negative_data_rejection": {"expected-statuses": ["400", "401", "403", "404", "405", "406", "409", "413",
                                                      "415", "422", "428", "429"]},
}
CONFIG = {
    # allow-extra-parameters off: the API ignores query parameters it does not name, as HTTP APIs do (a
    # proxy's or a browser's cache-buster must not break a request), and the document does not promise
    # otherwise; schemathesis would take an unnamed parameter for schema-breaking data.
    "generation": {"mode": "all", "max-examples": EXAMPLES, "deterministic": True, "allow-extra-parameters": False},
    "phases": {"stateful": {"enabled": False}},
    "checks": CHECKS_OFF,
}


@dataclass
class Fuzzer:
    client: object
    token: str


def _seed(client, host: str, token: str, tmp_path) -> dict[str, object]:
    """A procedure with every layer filled in; its ids are what the fuzzer's path parameters borrow."""
    headers = {"x-csrf-token": token}
    video = write_blob_video(tmp_path / "blob.mp4", frames=30).read_bytes()
    made = client.post(f"{host}/api/procedures", params={"filename": "blob.mp4"}, data=video, headers=headers)
    assert made.status_code == 201, made.text
    pid = made.json()["procedure"]["id"]
    prompts = [client.post(f"{host}/api/procedures/{pid}/prompts", json={"frame": f, "box": blob_box(f)},
                           headers=headers).json()["id"] for f in (5, 20)]
    tracked = client.post(f"{host}/api/procedures/{pid}/tracking", json={}, headers=headers)
    assert tracked.status_code == 202 and tracked.json()["status"] == "done", tracked.text
    tracks = client.get(f"{host}/api/procedures/{pid}/tracks").json()
    jobs = client.get(f"{host}/api/procedures/{pid}/jobs").json()["data"]
    upload = client.post(f"{host}/api/uploads", json={"filename": "x.mp4", "size": 100}, headers=headers).json()
    later = client.post(f"{host}/api/procedures", params={"filename": "later.mp4"}, data=video, headers=headers)
    assert later.status_code == 201, later.text
    later_id = later.json()["procedure"]["id"]
    for procedure in (pid, later_id):  # two examinations of one patient, for the patient routes' ids
        linked = client.post(f"{host}/api/procedures/{procedure}/patient", json={"patient_key": "FUZZ-0001"},
                             headers=headers)
        assert linked.status_code < 300, linked.text
    return {"procedure_id": pid, "prompt_id": prompts[0], "track_id": tracks[0]["id"], "job_id": jobs[-1]["id"],
            "upload_id": upload["id"], "registry_index": 3, "frame": 10, "kind": "viser",
            "patient_id": linked.json()["patient_id"], "earlier_id": pid, "later_id": later_id,
            "proposal_id": _proposal(pid, prompts[0])}


def _proposal(procedure_id: int, prompt_id: int) -> int:
    """A pending sighting proposal: a blob video's search seldom proposes one, and its routes need an id."""
    with session_scope() as session:
        proposal = SightingProposal(procedure_id=procedure_id, source_prompt_id=prompt_id, frame=25,
                                    x0=10, y0=10, x1=40, y1=40, score=0.7, rank=0)
        session.add(proposal)
        session.commit()
        return proposal.id


def _app():
    from app.main import create_app

    return create_app()


def SQL_BACKEND() -> str:  # noqa: N802 - read when the run ends, as the tests' database is known then
    from app.core.db import get_engine

    return get_engine().dialect.name


APP = _app()
KNOWN: dict[str, object] = {}  # the seeded procedure's ids, once the fixture made them
SENT: Counter[tuple[str, int]] = Counter()  # (operation, status) of every answer
everything = schemathesis.openapi.from_dict(APP.openapi(), config=SchemathesisConfig.from_dict(CONFIG)).exclude(
    path_regex=SKIPPED)
everything.app = APP


@everything.hook
def flatmap_path_parameters(context, path_parameters):
    real = {k: KNOWN[k] for k in path_parameters or {} if k in KNOWN}
    return st.sampled_from([path_parameters, {**path_parameters, **real}]) if real else st.just(path_parameters)


# Deletes run after everything else, the procedure's last: each takes rows that the others use (the
# coverage phase's boundary ids, 1 and up, name the seeded rows too).
PROCEDURE = "^/api/procedures/{procedure_id}$"
schema = everything.exclude(method="DELETE")
deletes = everything.include(method="DELETE").exclude(path_regex=PROCEDURE)
last = everything.include(method="DELETE", path_regex=PROCEDURE)


@pytest.fixture(scope="module")
def fuzzer(tmp_path_factory):
    """An admin (a physician's rights and the admin routes), logged in, and the seeded procedure."""
    with asgi.get_client(APP) as client:
        host = f"http://{asgi.HOST}"
        token = client.post(f"{host}/api/login", json={"email": new_user("admin"), "password": PASSWORD}
                            ).json()["csrf_token"]
        KNOWN.update(_seed(client, host, token, tmp_path_factory.mktemp("fuzz")))
        yield Fuzzer(client, token)
    with session_scope() as session:  # its failed logins would throttle the other tests' client
        session.exec(delete(LoginFailure).where(LoginFailure.client == "testclient"))


def _check(case, fuzzer: Fuzzer) -> None:
    response = case.call(session=fuzzer.client, headers={"x-csrf-token": fuzzer.token})
    SENT[(case.operation.label, response.status_code)] += 1
    if case.method.upper() == "POST" and response.status_code < 300:  # a re-run replaces the seed's tracks
        tracks = fuzzer.client.get(f"http://{asgi.HOST}/api/procedures/{KNOWN['procedure_id']}/tracks").json()
        KNOWN["track_id"] = tracks[0]["id"] if tracks else KNOWN["track_id"]
    case.validate_response(response, headers={"x-csrf-token": fuzzer.token})


HYPOTHESIS = settings(deadline=None, database=None, suppress_health_check=list(HealthCheck))


@pytest.mark.slow
@schema.parametrize()
@HYPOTHESIS
def test_the_api_keeps_its_contract(case, fuzzer):
    _check(case, fuzzer)


@pytest.mark.slow
@deletes.parametrize()
@HYPOTHESIS
def test_deletes_keep_the_contract(case, fuzzer):
    _check(case, fuzzer)


@pytest.mark.slow
@last.parametrize()
@HYPOTHESIS
def test_deleting_a_procedure_keeps_the_contract(case, fuzzer):
    _check(case, fuzzer)


@pytest.mark.slow
def test_every_operation_was_reached(fuzzer):
    """Runs after the contract tests: each operation was sent requests, and most got past validation
    and lookups to a success (a run that only ever met 404s and 422s would prove little). Random data
    seldom makes a playable video, a box inside the frame or a scored pair, so not every one does."""
    operations = {op.label for op in (r.ok() for r in everything.get_all_operations())}
    statuses = Counter()
    for (_, status), n in SENT.items():
        statuses[status] += n
    print(f"schemathesis on {SQL_BACKEND()}: {sum(SENT.values())} requests to {len({op for op, _ in SENT})} "
          f"operations; statuses {dict(sorted(statuses.items()))}")
    assert {op for op, _ in SENT} == operations, sorted(operations - {op for op, _ in SENT})
    succeeded = {op for op, status in SENT if status < 300}
    print(f"never a success: {sorted(operations - succeeded)}")
    assert len(succeeded) >= 2 / 3 * len(operations), sorted(operations - succeeded)
