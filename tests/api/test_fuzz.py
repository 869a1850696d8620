"""Schemathesis over the OpenAPI document, in process against the ASGI app, logged in as a physician
(session cookie + X-CSRF-Token), with every check it has but the ones turned off below (each with its
reason). Phases: the explicit examples, coverage (boundary values, each constraint broken in turn,
methods the path does not serve) and fuzzing, with positive and negative data. It fails on a 5xx, an
answer outside its declared schema or status codes, an OPTIONS or other unserved method without a
correct `Allow`, or schema-breaking data that is accepted.

Path ids are drawn half the time from a real procedure with prompts, tracks, a local cloud and identity
pairs, so that the routes get past their 404s; deletes never borrow them, so they cannot take those rows
from the other operations. Bounded by examples per operation (LESIONMAP_FUZZ_EXAMPLES, default 10);
runs on SQLite in `pytest -m slow` and on PostgreSQL in scripts/test-scaleout.sh."""

from __future__ import annotations

import os
from dataclasses import dataclass

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from schemathesis.config import SchemathesisConfig
from schemathesis.python import asgi

from tests.utils.users import PASSWORD, new_user
from tests.utils.videos import blob_box, write_blob_video

EXAMPLES = int(os.environ.get("LESIONMAP_FUZZ_EXAMPLES", "10"))
# Ending or changing the fuzzer's own session would turn every later request into a 401; a login it
# sent would count failures against its own client until the throttle answered 429.
SKIPPED = "^/api/(login|logout|me/password)$"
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
}
CONFIG = {
    "generation": {"mode": "all", "max-examples": EXAMPLES, "deterministic": True},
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
    return {"procedure_id": pid, "prompt_id": prompts[0], "track_id": tracks[0]["id"], "job_id": jobs[-1]["id"],
            "upload_id": upload["id"], "registry_index": 3, "frame": 10, "kind": "viser"}


def _app():
    from app.main import create_app

    return create_app()


APP = _app()
KNOWN: dict[str, object] = {}  # the seeded procedure's ids, once the fixture made them
schema = schemathesis.openapi.from_dict(APP.openapi(), config=SchemathesisConfig.from_dict(CONFIG)).exclude(
    path_regex=SKIPPED)
schema.app = APP


@schema.hook
def flatmap_path_parameters(context, path_parameters):
    if context.operation.method.upper() == "DELETE":
        return st.just(path_parameters)
    real = {k: KNOWN[k] for k in path_parameters or {} if k in KNOWN}
    return st.sampled_from([path_parameters, {**path_parameters, **real}]) if real else st.just(path_parameters)


@pytest.fixture(scope="module")
def fuzzer(tmp_path_factory):
    with asgi.get_client(APP) as client:
        host = f"http://{asgi.HOST}"
        token = client.post(f"{host}/api/login", json={"email": new_user("physician"), "password": PASSWORD}
                            ).json()["csrf_token"]
        KNOWN.update(_seed(client, host, token, tmp_path_factory.mktemp("fuzz")))
        yield Fuzzer(client, token)


@pytest.mark.slow
@schema.parametrize()
@settings(deadline=None, database=None, suppress_health_check=list(HealthCheck))
def test_the_api_keeps_its_contract(case, fuzzer):
    case.call_and_validate(session=fuzzer.client, headers={"x-csrf-token": fuzzer.token})
