"""Layer 1 gives the same topology for the same video and params whatever ran before in the process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.pipeline.topology import TopologyParams, run_topology


@pytest.fixture(scope="module")
def small_procedure(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from app.synth import SynthConfig, generate

    # small frames carry few ORB corners, so many pairs are degenerate (83 where RANSAC finds no model;
    # before the fix the calibration's chance-inlier percentile read 492 in a fresh process, then 267)
    truth = generate(SynthConfig(speed="fast", frames=80, width=128, height=112, lesions=1, seed=7),
                     tmp_path_factory.mktemp("synth"))
    return truth.video_path


def _perturb_process_state() -> None:
    """What an earlier job may have left behind: cv2's global RNG moved on, freed buffers of junk."""
    cv2.setRNGSeed(987654321)
    cv2.randu(np.empty((256, 256), np.float32), 0, 1)
    rng = np.random.default_rng(5)
    pa = rng.uniform(0, 300, (200, 2)).astype(np.float32)
    cv2.findFundamentalMat(pa, pa + rng.normal(0, 2, pa.shape).astype(np.float32), cv2.FM_RANSAC, 2.0, 0.99)
    for n in range(8, 400):
        junk = [np.full((n, 1), 9, np.uint8) for _ in range(64)]   # more than numpy caches per size
        del junk


def _without_timings(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k != "timings_s"}


def _comparable(doc: dict) -> dict:
    return json.loads(json.dumps(_without_timings(doc)))


def test_run_topology_twice_in_one_process_is_identical(small_procedure):
    params = TopologyParams(stride=1)
    first = run_topology(small_procedure, params)
    _perturb_process_state()
    second = run_topology(small_procedure, params)
    a, b = _comparable(first.to_json()), _comparable(second.to_json())
    assert a["calibration"]["source"] == "recalibrated"
    # calibration first: when the rest differs, this says why
    assert a["calibration"] == b["calibration"]
    assert a["nodes"] == b["nodes"] and a["rejected"] == b["rejected"] and a["mapping"] == b["mapping"]
    assert a["variants"] == b["variants"]          # assignments and revisit events of every variant
    assert a == b
    assert np.array_equal(first.descriptors, second.descriptors)


def test_a_fresh_process_agrees_with_a_warm_one(small_procedure, tmp_path):
    """The worker and `analyze` each run Layer 1 in a process with its own history: the first call in a
    fresh process is the case that differed (4 nodes there against 12 on later calls, once)."""
    out = tmp_path / "fresh.json"
    code = ("import json, sys; from pathlib import Path; from app.pipeline.topology import TopologyParams, "
            "run_topology; doc = run_topology(Path(sys.argv[1]), TopologyParams(stride=1)).to_json(); "
            "Path(sys.argv[2]).write_text(json.dumps(doc))")
    subprocess.run([sys.executable, "-c", code, str(small_procedure), str(out)], check=True, timeout=300)
    fresh = json.loads(out.read_text())
    run_topology(small_procedure, TopologyParams(stride=1))     # this process is warm from here on
    _perturb_process_state()
    warm = run_topology(small_procedure, TopologyParams(stride=1)).to_json()
    assert _comparable(fresh)["calibration"] == _comparable(warm)["calibration"]
    assert _comparable(fresh) == _comparable(warm)


def test_opencv_thread_count_does_not_change_the_topology(small_procedure):
    # the worker and analyze may leave OpenCV's pool at different sizes; reductions must not follow it
    threads = cv2.getNumThreads()
    try:
        docs = []
        for n in (1, 4):
            cv2.setNumThreads(n)
            docs.append(_comparable(run_topology(small_procedure, TopologyParams(stride=1)).to_json()))
    finally:
        cv2.setNumThreads(threads)
    assert docs[0] == docs[1]


class _Stop(Exception):
    pass


def test_overlapping_runs_give_opencv_its_thread_count_back(monkeypatch, tmp_path):
    """Two runs in worker threads, the second starting while the first decodes and ending after it:
    each saved and restored cv2's thread count alone, so the second restored the first's 1 for good."""
    import threading

    import app.pipeline.topology.run as run_module

    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen: dict[str, int] = {}

    def decode(video_path, *args, **kwargs):
        if video_path.name == "a":
            a_in.set()
            b_in.wait(10)
        else:
            b_in.set()
            a_out.wait(10)
            seen["b_after_a_left"] = cv2.getNumThreads()
        raise _Stop

    def run(name: str) -> None:
        try:
            run_topology(tmp_path / name)
        except _Stop:
            pass

    monkeypatch.setattr(run_module, "decode_features", decode)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(max(2, threads))
    try:
        before = cv2.getNumThreads()
        ta = threading.Thread(target=run, args=("a",))
        tb = threading.Thread(target=run, args=("b",))
        ta.start()
        assert a_in.wait(10)
        tb.start()
        ta.join(10)
        a_out.set()
        tb.join(10)
        after = cv2.getNumThreads()
    finally:
        cv2.setNumThreads(threads)
    assert seen["b_after_a_left"] == 1        # still decoding: still single-threaded
    assert after == before
