"""The whole-procedure benchmark's own parts: box scaling, the procedure it builds, the job-row
arithmetic, the statistics and the table; and, marked slow, a short run end to end."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import bench_procedure as bp  # noqa: E402


def test_scaled_boxes_cover_the_scaled_pixels():
    assert bp.scale_box((10, 20, 30, 41), 4.0, 4.0, 1240, 1080) == (40, 80, 120, 164)
    # Not a whole factor: the start rounds down and the end up, so no covered pixel is lost.
    assert bp.scale_box((1, 1, 3, 3), 1.5, 2.5, 100, 100) == (1, 2, 5, 8)
    # Clipped to the frame.
    assert bp.scale_box((300, 260, 310, 270), 4.0, 4.0, 1230, 1070) == (1200, 1040, 1230, 1070)


def test_seen_twice_counts_observation_runs():
    manifest = {"lesions": [{"unique_id": "a", "observations": [{"first": 0, "last": 5}, {"first": 90, "last": 99}]},
                            {"unique_id": "b", "observations": [{"first": 3, "last": 40}]},
                            {"unique_id": "c", "observations": []}]}
    assert bp.seen_twice(manifest) == ["a"]


def test_latency_summary():
    s = bp.latency_summary([float(v) for v in range(1, 101)])
    assert s == {"n": 100, "p50_ms": 50.5, "p95_ms": 95.0, "max_ms": 100.0}
    assert bp.latency_summary([])["p95_ms"] is None


def _job(id, stage, status="done", start=None, end=None, parent=None, attempts=1):
    return {"id": id, "stage": stage, "status": status, "parent_id": parent, "attempts": attempts,
            "started_at": start, "finished_at": end, "error": None, "message": ""}


JOBS = [
    _job(1, "ingest", start="2026-12-16T22:00:00", end="2026-12-16T22:00:10"),
    _job(2, "topology", start="2026-12-16T22:00:10", end="2026-12-16T22:01:40.5"),
    _job(3, "tracking", start="2026-12-16T22:01:41", end="2026-12-16T22:02:41"),
    _job(4, "tracking.prompt", start="2026-12-16T22:01:42", end="2026-12-16T22:02:02", parent=3),
    _job(5, "tracking.prompt", start="2026-12-16T22:02:02", end="2026-12-16T22:02:40", parent=3),
    _job(6, "identity", start="2026-12-16T22:02:41+00:00", end="2026-12-16T22:02:43+00:00"),
]


def test_stage_rows_fold_parts_into_their_stage():
    rows = bp.stage_rows(list(reversed(JOBS)))
    assert [r["stage"] for r in rows] == ["ingest", "topology", "tracking", "identity"]
    assert rows[1]["wall_s"] == 90.5 and rows[1]["parts"] == 0 and rows[1]["parts_s"] is None
    assert rows[2] == {"stage": "tracking", "status": "done", "attempts": 1, "wall_s": 60.0, "parts": 2,
                       "parts_s": 58.0, "part_max_s": 38.0}
    # A naive timestamp is UTC, as the job rows write it.
    assert bp.parse_time("2026-12-16T22:02:41") == bp.parse_time("2026-12-16T22:02:41+00:00")
    first, last = bp.jobs_span(JOBS)
    assert last - first == 163.0


def test_all_done_needs_every_stage_and_refuses_a_failure():
    assert bp.all_done(JOBS, required=("ingest", "tracking", "identity"))
    assert not bp.all_done(JOBS)  # no local3d yet
    busy = JOBS + [_job(7, "local3d", status="waiting"), _job(8, "local3d.track", status="running", parent=7)]
    assert bp.running_stages(busy) == ("local3d",)
    assert not bp.all_done(busy, required=("ingest",))
    assert bp.stage_done(busy, "ingest") and not bp.stage_done(busy, "local3d")
    with pytest.raises(RuntimeError, match="job 9 .local3d. failed"):
        bp.all_done(JOBS + [_job(9, "local3d", status="failed")])
    with pytest.raises(RuntimeError, match="job 9 .local3d. failed"):
        bp.stage_done(JOBS + [_job(9, "local3d", status="failed")], "local3d")


def test_profile_summary_ranks_functions_by_samples():
    raw = ("process 1:\"worker\";thread (0x1);main (a.py:1);track (t.py:5);flow (f.py:9) 30\n"
           "process 1:\"worker\";thread (0x1);main (a.py:1);track (t.py:7) 10\n"
           "main (a.py:2);fuse (g.py:2) 60\n")
    rows = bp.profile_summary(raw, top=3)
    assert rows == [{"function": "main (a.py)", "inclusive": 1.0, "self": 0.0},
                    {"function": "fuse (g.py)", "inclusive": 0.6, "self": 0.6},
                    {"function": "track (t.py)", "inclusive": 0.4, "self": 0.1}]
    assert bp.profile_summary("") == []


def test_format_table_aligns_columns():
    text = bp.format_table([{"what": "a", "n": 1}, {"what": "longer", "n": 1234, "x": None}], ["what", "n", "x"])
    assert text.splitlines() == ["what       n  x", "a          1   ", "longer  1234   "]


def test_peak_rss_follows_a_child_process():
    child = subprocess.Popen([sys.executable, "-c", "import time; b = bytearray(64 << 20); time.sleep(30)"])
    try:
        deadline = time.monotonic() + 20
        rss = bp.PeakRss({"me": [bp.os.getpid()]})
        while time.monotonic() < deadline:
            rss.sample()
            if rss.peaks["me"].get(child.pid, 0) >= 64:
                break
            time.sleep(0.1)
        assert child.pid in bp.process_tree(bp.os.getpid())
        result = rss.result()["me"]
        assert result["processes"] >= 2 and result["peak_mb"] >= 64
    finally:
        child.kill()
        child.wait()


def test_the_procedure_is_upscaled_with_its_boxes(tmp_path):
    from app.pipeline.video import probe
    from app.synth import load_truth

    proc = bp.ensure_procedure(tmp_path, frames=6, lesions=3, seed=7, min_seen_twice=0, size=(620, 540))
    meta = json.loads((proc / "procedure.json").read_text())
    truth = load_truth(Path(meta["synth"]))
    info = probe(proc / "video.mp4")
    assert (info.width, info.height, info.frame_count) == (620, 540, 6)
    assert meta["render_size"] == list(bp.RENDER_SIZE) and meta["frames"] == 6
    boxed = 0
    for i in range(6):
        root = ET.parse(proc / "voc" / f"{i:06d}.xml").getroot()
        assert (root.findtext("size/width"), root.findtext("size/height")) == ("620", "540")
        got = [(o.findtext("unique_id"), tuple(int(o.findtext(f"bndbox/{k}")) for k in ("xmin", "ymin", "xmax", "ymax")))
               for o in root.iter("object")]
        assert got == [(u, tuple(2 * int(v) for v in b)) for u, b in truth.boxes(i)]
        boxed += bool(got)
    assert boxed  # the check above compared some boxes
    # Cached: a second call builds nothing.
    stamp = (proc / "video.mp4").stat().st_mtime_ns
    assert bp.ensure_procedure(tmp_path, 6, 3, 7, 0, size=(620, 540)) == proc
    assert (proc / "video.mp4").stat().st_mtime_ns == stamp
    # Played twice: the same render (cached), twice the frames, the VOC files numbered on, the boxes on
    # the first pass only.
    twice = bp.ensure_procedure(tmp_path, 12, 3, 7, 0, size=(620, 540), repeat=2)
    assert probe(twice / "video.mp4").frame_count == 12
    for i in range(6):
        a, b = (ET.parse(twice / "voc" / f"{k:06d}.xml").getroot() for k in (i, i + 6))
        assert a.findtext("filename").endswith(f"_{i}.jpg") and b.findtext("filename").endswith(f"_{i + 6}.jpg")
        assert ET.tostring(a) == ET.tostring(ET.parse(proc / "voc" / f"{i:06d}.xml").getroot())
        assert not list(b.iter("object"))
    with pytest.raises(SystemExit, match="whole number"):
        bp.ensure_procedure(tmp_path, 13, 3, 7, 0, repeat=2)
    with pytest.raises(SystemExit, match="lesions are seen twice"):
        bp.ensure_procedure(tmp_path, 6, 3, 7, min_seen_twice=4, size=(640, 560))


@pytest.mark.slow
def test_a_short_procedure_end_to_end(tmp_path):
    """The whole server path on 120 frames: every stage done through the queue, the figures written."""
    out = tmp_path / "figures.json"
    assert bp.main(["--frames", "120", "--lesions", "2", "--min-seen-twice", "0", "--cache", str(tmp_path / "cache"),
                    "--work", str(tmp_path / "work"), "--sample-interval", "0.2", "--json", str(out)]) == 0
    fig = json.loads(out.read_text())
    run = fig["sqlite"]
    done = {s["stage"] for s in run["stages"] if s["status"] == "done"}
    assert set(bp.STAGES) <= done
    assert run["prompts"] >= 1 and run["tracks"] == run["prompts"] and run["lesions_in_record"] >= 1
    assert all(s["parts"] == run["tracks"] for s in run["stages"] if s["stage"] in ("tracking", "local3d"))
    assert run["peak_rss"]["serve"]["peak_mb"] > 50 and run["peak_rss"]["worker"]["peak_mb"] > 50
    assert fig["whole_vs_decode"] > 1 and run["whole_s"] >= run["stages_span_s"]
    assert all(v["status"] == 200 for k, v in run["page"].items() if "each track" not in k)
    assert run["latency_idle"]["frame"]["n"] == 20 and run["latency_idle"]["frame"]["not_200"] == 0
