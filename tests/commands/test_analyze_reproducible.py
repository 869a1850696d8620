"""`lesionmap analyze` in a fresh process and in one that already ran stages give the same run directory.

The worker and `analyze` each run the stages in a process with its own history; an earlier version saw Layer 1
give 4 nodes on the first call in a fresh process and 12 on later ones. This runs analyze once in a new
interpreter and twice here, with cv2's global RNG and the heap disturbed in between, on an app.synth
procedure small enough that many frame pairs have too few ORB corners for RANSAC to find a model.
Before the fix the fresh run calibrated a chance-inlier level of 486 to 523, the warm ones 171."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main

pytestmark = pytest.mark.slow       # rendering and three analyze runs: about 25 s on 2 cores

RUN_FILES = ("topology.json", "tracks.json", "local3d.json", "identity.json", "record.json")


@pytest.fixture(scope="module")
def procedure(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from app.synth import SynthConfig, generate

    root = tmp_path_factory.mktemp("synth")
    truth = generate(SynthConfig(speed="fast", frames=120, width=160, height=144, lesions=1, seed=7), root)
    seen = [i for i in range(truth.frame_count) if truth.boxes(i)]
    # the lesion on the way in and on the way out: two tracks, so identity scores a pair
    picks = [seen[len(seen) // 5], seen[4 * len(seen) // 5]]
    prompts = root / "prompts.json"
    prompts.write_text(json.dumps([{"frame": f, "box": list(truth.boxes(f)[0][1]), "label": "polyp"} for f in picks]))
    return truth.video_path, prompts


def _comparable(name: str, doc: dict) -> dict:
    """The document without what measures the run rather than the video: times and the run's own folder."""
    if name == "topology.json":
        doc = {k: v for k, v in doc.items() if k != "timings_s"}
    if name == "record.json":
        doc = {**doc, "provenance": {k: v for k, v in doc["provenance"].items()
                                     if k not in ("created_at", "started_at", "stage_times")}}
    return doc


def _run_dir(out: Path) -> dict[str, dict]:
    return {name: _comparable(name, json.loads((out / name).read_text())) for name in RUN_FILES}


def _disturb() -> None:
    cv2.setRNGSeed(424242)
    cv2.randu(np.empty((256, 256), np.float32), 0, 1)
    cv2.kmeans(np.random.default_rng(1).random((300, 3), np.float32), 5, None,
               (cv2.TERM_CRITERIA_MAX_ITER, 5, 0), 1, cv2.KMEANS_PP_CENTERS)
    for n in range(8, 400):
        junk = [np.full((n, 1), 9, np.uint8) for _ in range(64)]   # more than numpy caches per size
        del junk


def test_analyze_gives_the_same_run_in_a_fresh_and_a_warm_process(procedure, tmp_path):
    video, prompts = procedure
    fresh = tmp_path / "fresh"
    subprocess.run([sys.executable, "-m", "app.cli", "analyze", str(video), "--out", str(fresh),
                    "--prompts", str(prompts)], check=True, timeout=600, capture_output=True)
    runs = [_run_dir(fresh)]
    for name in ("warm1", "warm2"):
        _disturb()
        assert main(["analyze", str(video), "--out", str(tmp_path / name), "--prompts", str(prompts)]) == 0
        runs.append(_run_dir(tmp_path / name))
    for other in runs[1:]:
        # calibration first: when Layer 1 differs, this names why
        assert other["topology.json"]["calibration"] == runs[0]["topology.json"]["calibration"]
        for name in RUN_FILES:
            assert other[name] == runs[0][name], name
    # and what was compared holds every layer
    record = runs[0]["record.json"]
    assert record["topology"]["node_count"] >= 1 and len(record["lesions"]) >= 1
    assert len(runs[0]["tracks.json"]["tracks"]) == 2 and runs[0]["identity.json"]["pairs"]
    assert runs[0]["local3d.json"]["clouds"]
