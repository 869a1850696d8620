"""The server's record does not depend on the order its jobs ran in: the documented flow (upload, import VOC,
start tracking at once) through the API and a real huey consumer with 1 and 2 job threads gives the record
`lesionmap analyze` gives for the same inputs, apart from ids, timestamps and timings.

The orders are forced, not hoped for: a gate in front of the runner's start check (the same check
`Stage.waits_for` uses, so a held job goes back to the queue as a waiting identity does) holds Layer 1 until the
tracking parts are done, and the tracking join until Layer 1 is done or the other way round. Before the fix, the
parts read no topology, Layer 1's refresh found no tracks to refresh, and the join saved the parts' empty node
context: every lesion lost its nodes."""

from __future__ import annotations

import re
import signal
import time
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from huey.consumer import Consumer
from sqlmodel import select

from app.core.config import get_settings
from app.core.db import session_scope
from app.models import Job, JobStatus
from app.workers import runner
from app.workers.queue import huey
from tests.utils.users import login, new_user

TRACK_IN_WORDS = re.compile(r"\b(tracks?|matches|with|and) (\d+)\b(?!\.)")
ENDED = (JobStatus.done, JobStatus.failed, JobStatus.cancelled)
# Where tracking races ingest, a registry stride of 2 (a real procedure's, above 5,000 frames) on this short video:
# a stage that reads ingest's stride before ingest saved it sees the placeholder 1. (Layer 1 finds no nodes at
# that stride here, so the other orders keep stride 1.)
STRIDE_2 = {"tracking before ingest": {"long_procedure_frames": 100}}


@pytest.fixture(scope="module")
def case(tmp_path_factory: pytest.TempPathFactory):
    """A procedure with two lesions, each seen twice (four VOC prompts), and `analyze`'s record of it with
    some settings changed (made once each)."""
    from app.stages.in_process import analyze
    from app.synth import SynthConfig, generate

    root = tmp_path_factory.mktemp("procedure")
    # seed 8: both trackers give two lesions here, each of two tracks identity auto-merges (with seed 7 the
    # default tracker's second sightings of this 160x144 case go to review, and the comparison would cover
    # no merged lesion's node list)
    truth = generate(SynthConfig(speed="fast", frames=160, width=160, height=144, lesions=2, seed=8), root)
    records: dict[str, dict[str, Any]] = {}

    def reference(**changed: Any) -> dict[str, Any]:
        key = ",".join(f"{k}={v}" for k, v in sorted(changed.items()))
        if key not in records:
            records[key] = analyze(truth.video_path, root / f"run-{len(records)}",
                                   get_settings().model_copy(update=changed), report=lambda *_: None,
                                   done=lambda *_: None, voc=truth.voc_dir)
        return records[key]

    default = reference()
    assert all(lesion["nodes"] for lesion in default["lesions"]) and len(default["lesions"]) == 2
    assert default["procedure"]["stride"] == 1
    return truth.video_path, truth.voc_dir, reference


@pytest.fixture
def consumer(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch):
    """A huey consumer in this process with `request.param` job threads, as `lesionmap worker` runs one."""
    monkeypatch.setattr(runner, "RETRY_LATER_S", 0.2)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    huey.immediate = False
    worker = Consumer(huey, workers=request.param, worker_type="thread", periodic=False, initial_delay=0.05,
                      max_delay=0.2, check_worker_health=False)
    worker.start()
    try:
        yield worker
    finally:
        worker.stop(graceful=True)
        huey.immediate = True
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def _jobs(procedure_id: int) -> list[Job]:
    with session_scope(write=False) as session:
        return list(session.exec(select(Job).where(Job.procedure_id == procedure_id).order_by(Job.id)).all())


def _held(job_id: int, order: str, checked: set[int]) -> bool:
    """Whether the forced order keeps this job from starting yet (`checked`: the jobs whose start was
    checked so far)."""
    with session_scope(write=False) as session:
        job = session.get(Job, job_id)
        jobs = list(session.exec(select(Job).where(Job.procedure_id == job.procedure_id)).all())
    parts = [j for j in jobs if j.stage == "tracking.prompt"]
    tracking = [j for j in jobs if j.stage == "tracking"]
    parts_pending = not parts or any(p.status != JobStatus.done for p in parts)
    if order == "tracking before ingest":
        # ingest once tracking was offered a start, and ran its parts if it took it
        return job.stage == "ingest" and (not any(t.id in checked for t in tracking) or (parts and parts_pending))
    if job.stage == "topology":
        if order == "parts, layer 1, join":
            return parts_pending
        return not tracking or any(t.status != JobStatus.done for t in tracking)
    is_join = job.stage == "tracking" and bool(parts)
    topology_done = any(j.stage == "topology" and j.status == JobStatus.done for j in jobs)
    return order == "parts, layer 1, join" and is_join and not topology_done


@pytest.fixture
def order(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    start_check, checked = runner._before_start, set()

    def gated(job_id: int):
        stage, wait_s = start_check(job_id)
        held = stage is not None and _held(job_id, request.param, checked)
        checked.add(job_id)
        return stage, max(wait_s, runner.RETRY_LATER_S if held else 0.0)

    monkeypatch.setattr(runner, "_before_start", gated)
    return request.param


def _wait_until_settled(procedure_id: int, after: int = 0, timeout_s: float = 180) -> list[Job]:
    """The procedure's jobs once all ended, an identity job asked for after job `after` among them."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        jobs = _jobs(procedure_id)
        if any(j.stage == "identity" and j.id > after for j in jobs) and all(j.status in ENDED for j in jobs):
            return jobs
        time.sleep(0.1)
    raise AssertionError("jobs did not settle: " + ", ".join(f"{j.id} {j.stage} {j.status}" for j in _jobs(procedure_id)))


def comparable(record: dict[str, Any]) -> dict[str, Any]:
    """The record less what names the run rather than the video: ids (tracks numbered in order instead),
    where files are served from, timestamps and timings."""
    tracks = sorted(t["track_id"] for lesion in record["lesions"] for t in lesion["tracks"])
    track_no = {t: i for i, t in enumerate(tracks, start=1)}

    def pair(p: dict[str, Any]) -> dict[str, Any]:
        out = {**p, "a": track_no.get(p["a"], "other"), "b": track_no.get(p["b"], "other")}
        if "reason" in p:  # "... but track 5 matches 7, co-visible with 8 ...", "... join tracks 5 and 8 ..."
            out["reason"] = TRACK_IN_WORDS.sub(lambda m: f"{m[1]} #{track_no.get(int(m[2]), m[2])}", p["reason"])
        return out

    def track(t: dict[str, Any]) -> dict[str, Any]:
        local3d = t["local3d"] and {k: v for k, v in t["local3d"].items() if k not in ("ply", "viser")}
        prompt = t["prompt"] and {k: v for k, v in t["prompt"].items() if k != "id"}  # analyze's have none
        return {**t, "track_id": track_no[t["track_id"]], "prompt": prompt, "local3d": local3d,
                "representative_image": t["representative_image"] is not None}

    lesions = sorted(({**lesion, "lesion_id": None, "tracks": [track(t) for t in lesion["tracks"]],
                       "identity": {"edges": [pair(e) for e in lesion["identity"]["edges"]],
                                    "pairs": [pair(p) for p in lesion["identity"]["pairs"]]}}
                      for lesion in record["lesions"]), key=lambda lesion: lesion["tracks"][0]["track_id"])
    provenance = {k: v for k, v in record["provenance"].items()
                  if k not in ("run_id", "source", "created_at", "started_at", "stage_times")}
    return {**record, "provenance": provenance, "lesions": lesions}


# The first two lost what a stage derived before the fix: every node context, and ingest's stride (tracks were
# tracked at the placeholder stride 1). The third (Layer 1 refreshing tracks that exist, identity waiting for it)
# held already. The fast suite runs the first (about 12 s a run, and 15 s for the reference); the slow one all.
ORDERS = ["parts, layer 1, join", pytest.param("tracking before ingest", marks=pytest.mark.slow),
          pytest.param("tracking, layer 1", marks=pytest.mark.slow)]


@pytest.mark.parametrize("order", ORDERS, indirect=True)
@pytest.mark.parametrize("consumer", [1, 2], indirect=True, ids=["1-thread", "2-threads"])
def test_the_server_gives_analyzes_record_whatever_order_its_jobs_ran_in(case, consumer, order, app, monkeypatch):
    video, voc, reference = case
    changed = STRIDE_2.get(order, {})
    for name, value in changed.items():
        monkeypatch.setattr(get_settings(), name, value)
    expected = reference(**changed)
    with TestClient(app, follow_redirects=False) as client:
        login(client, new_user("physician"))
        pid = _upload_and_track(client, video, voc, wait_for_ingest=order != "tracking before ingest")
        jobs = _wait_until_settled(pid)
        assert all(j.status == JobStatus.done for j in jobs), [(j.stage, j.status, j.error) for j in jobs]
        _assert_order(jobs, order)
        record = client.get(f"/api/procedures/{pid}/record").json()
    assert comparable(record) == comparable(expected)


@pytest.mark.slow
@pytest.mark.parametrize("consumer", [2], indirect=True, ids=["2-threads"])
def test_a_new_entry_cut_gives_analyzes_record_at_that_cut(case, consumer, app):
    """Layer 1 saved again after every layer was built: node contexts, identity and lesions follow it."""
    video, voc, reference = case
    cut = 50  # the median is 80
    expected = reference(entry_cut=cut)
    with TestClient(app, follow_redirects=False) as client:
        login(client, new_user("physician"))
        pid = _upload_and_track(client, video, voc, wait_for_ingest=True)
        _wait_until_settled(pid)
        moved = client.post(f"/api/procedures/{pid}/topology/cut", json={"video_frame": cut})
        assert moved.status_code == 202, moved.text
        jobs = _wait_until_settled(pid, after=moved.json()["id"])
        assert all(j.status == JobStatus.done for j in jobs), [(j.stage, j.status, j.error) for j in jobs]
        record = client.get(f"/api/procedures/{pid}/record").json()
    assert record["topology"]["entry_cut"] == {**expected["topology"]["entry_cut"], "source": "physician"}

    def cut_apart(doc: dict[str, Any]) -> dict[str, Any]:
        """A physician's cut is no setting: the config and where the cut came from differ, as they should."""
        doc = comparable(doc)
        provenance = {k: v for k, v in doc["provenance"].items() if k not in ("config", "config_hash")}
        return {**doc, "provenance": provenance,
                "topology": {**doc["topology"], "entry_cut": {**doc["topology"]["entry_cut"], "source": None}}}

    assert cut_apart(record) == cut_apart(expected)
    assert cut_apart(record) != cut_apart(reference())  # the cut changed what was compared


def _upload_and_track(client: TestClient, video: Path, voc: Path, wait_for_ingest: bool) -> int:
    """The documented flow: upload, import the VOC files, start tracking. Returns the procedure id."""
    upload = client.post("/api/procedures", params={"filename": video.name, "name": video.name},
                         content=video.read_bytes())
    assert upload.status_code == 201, upload.text
    pid, ingest_id = upload.json()["procedure"]["id"], upload.json()["job"]["id"]
    deadline = time.monotonic() + 60
    while wait_for_ingest and client.get(f"/api/jobs/{ingest_id}").json()["status"] != "done":
        assert time.monotonic() < deadline, "ingest did not finish"
        time.sleep(0.05)
    files = [("files", (p.name, p.read_bytes(), "application/xml")) for p in sorted(voc.glob("*.xml"))]
    imported = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
    assert imported.status_code == 201, imported.text
    tracking = client.post(f"/api/procedures/{pid}/tracking", json={})
    assert tracking.status_code == 202, tracking.text
    return pid


def _assert_order(jobs: list[Job], order: str) -> None:
    """The jobs ran in the order forced."""
    created = {j.stage: j.created_at for j in jobs if j.parent_id is None}
    started = {j.stage: j.started_at for j in jobs if j.parent_id is None}
    finished = {j.stage: j.finished_at for j in jobs if j.parent_id is None}
    parts_done = max(j.finished_at for j in jobs if j.stage == "tracking.prompt")
    if order == "tracking before ingest":
        assert created["tracking"] < finished["ingest"]
        return
    assert started["topology"] > parts_done
    if order == "tracking, layer 1":
        assert started["topology"] > finished["tracking"]
    else:
        assert finished["tracking"] > finished["topology"]
