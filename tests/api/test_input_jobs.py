"""The generic jobs route checks a stage's params against that stage's model: a negative
entry cut or a key the stage does not read is a 422 that names it, and no job is stored."""

from __future__ import annotations

import pytest

from app.core.fields import INT64_MAX
from app.stages import STAGES


def _jobs(client, pid):
    return client.get(f"/api/procedures/{pid}/jobs").json()["count"]


BAD = [
    ("topology", {"entry_cut_frame": -50}, "entry_cut_frame"),
    ("topology", {"entry_cut_frame": 30}, "beyond the video's last frame 29"),
    ("topology", {"entry_cut_frame": "soon"}, "entry_cut_frame"),
    ("topology", {"entry_cut_frame": INT64_MAX + 1}, "entry_cut_frame"),
    ("localize", {}, "entry_cut_frame"),
    ("topology", {"entry_cut": 5}, "entry_cut"),
    ("tracking", {"prompt_ids": [0]}, "prompt_ids.0"),
    ("tracking", {"prompt_ids": "all"}, "prompt_ids"),
    ("local3d", {"track_ids": [INT64_MAX + 1]}, "track_ids.0"),
    ("identity", {"threshold": 0.1}, "threshold"),
    ("ingest", {"x": "y" * 1000}, "x"),
    ("cross_exam", {}, "earlier"),
    ("cross_exam", {"earlier": 0}, "earlier"),
]


def test_bad_stage_params_are_422_and_store_no_job(client, procedure):
    # One procedure for every case: each upload runs ingest and topology.
    pid = procedure["id"]
    before = _jobs(client, pid)
    for stage, params, words in BAD:
        response = client.post(f"/api/procedures/{pid}/jobs", json={"stage": stage, "params": params})
        assert response.status_code == 422, (stage, params, response.text)
        assert response.json()["detail"]["message"] == f"bad params for the {stage} stage"
        assert words in str(response.json()["detail"]["problems"]), (stage, params, response.text)
    assert _jobs(client, pid) == before


def test_good_params_run_the_stage(client, procedure):
    pid = procedure["id"]
    response = client.post(f"/api/procedures/{pid}/jobs", json={"stage": "local3d", "params": {"track_ids": [7]}})
    assert response.status_code == 201, response.text
    assert response.json()["status"] == "done" and response.json()["params"] == {"track_ids": [7]}


def test_every_stage_declares_the_params_its_run_code_reads():
    declared = {name: sorted(stage.params.model_fields) for name, stage in STAGES.items()}
    assert declared == {"ingest": [], "topology": ["entry_cut_frame"], "localize": ["entry_cut_frame"],
                        "tracking": ["prompt_ids"], "local3d": ["track_ids"], "identity": [],
                        "proposals": ["track_ids"], "tracking.correct": [], "cross_exam": ["earlier"]}


@pytest.mark.parametrize("method, path", [("get", "/api/jobs/{n}"), ("post", "/api/jobs/{n}/cancel"),
                                          ("post", "/api/jobs/{n}/retry")])
def test_job_ids_past_int64_are_422(client, method, path):
    response = getattr(client, method)(path.format(n=INT64_MAX + 1))
    assert response.status_code == 422, response.text
    assert getattr(client, method)(path.format(n=INT64_MAX)).status_code == 404
