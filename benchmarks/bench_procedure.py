"""A whole procedure through the server path, measured: a real one has about 45,000 frames at 1240x1080.

    python benchmarks/bench_procedure.py                      # 45,000 frames at 1240x1080 (built once, cached)
    python benchmarks/bench_procedure.py --frames 3000        # a quick run
    python benchmarks/bench_procedure.py --frames 45000 --repeat 5  # a 9,000-frame render played 5 times
    python benchmarks/bench_procedure.py --frames 3000 --scaleout --json out.json

The procedure: `lesionmap synth` at 310x270 (a quarter of 1240x1080 each way; app.synth at the default,
realistic camera speed), upscaled to 1240x1080 through libx264 with its VOC boxes scaled the same way.
Both are cached under --cache (outside the git tree); a lesion counts as seen twice when the manifest
lists two or more observations of it (insertion and withdrawal, or a re-pass).

The run: a throw-away data dir; `lesionmap createuser`, `lesionmap serve --no-worker` and a separate
`lesionmap worker` process (SQLite database, SQLite queue: the defaults); login over HTTP, the resumable
chunked upload the browser does (8 MiB chunks), the VOC folder imported as prompts once ingest is done,
tracking started as the viewer's "track" button does, then every stage through the queue until no job
is left. Then the lesion record export and the procedure page's data endpoints, once each.

Printed: decode-only time of the same file (every frame decoded and converted to RGB at the stages'
working width, 320 px, app.pipeline.video.iter_frames, in this process before the run), wall time per
stage from the job rows (started_at to finished_at; the fan-out stages' parts summed beside it), the
whole (upload start to the last job's finish) as a ratio of decode-only, peak RSS (VmHWM) of every
process of the serve and worker process trees, sampled each second, and API latency p50/p95 of the
frame (a random registry index: a cold decode), timeline (topology/assignments, what the timeline
draws) and tracks endpoints, sampled from a thread while a job runs, and again with the worker idle.

--scaleout adds the wall time of the same procedure with 1 and with 2 `lesionmap worker` processes on
PostgreSQL and Redis, started on loopback by scripts/pg-redis.sh (the benchmark runs itself under it)."""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_topology import machine, repeat_video  # noqa: E402

from app.pipeline.registry import choose_stride  # noqa: E402

SOURCE_SIZE = (1240, 1080)
RENDER_SIZE = (310, 270)  # a quarter each way: app.synth renders ~20-30 frames/s at this size on 2 cores
WORK_WIDTH = 320  # the stages' decode width (Layer 1's work_width, the tracker's)
STAGES = ("ingest", "topology", "tracking", "local3d", "identity")
TERMINAL = ("done", "failed", "cancelled")
CHUNK = 8 * 1024 * 1024  # what app/static/js/upload.js sends
EMAIL, PASSWORD = "bench@example.org", "bench-procedure-pass"
ENDPOINTS = ("frame", "timeline", "tracks")


# --- pure parts -------------------------------------------------------------------------------------


def scale_box(box, sx: float, sy: float, width: int, height: int) -> tuple[int, int, int, int]:
    """A box (x0, y0 = first pixel column/row, x1, y1 = last + 1) on a frame scaled by (sx, sy): the
    pixels it covers span [x0 * sx, x1 * sx), so the start rounds down and the end up."""
    x0, y0, x1, y1 = box
    return (max(0, math.floor(x0 * sx)), max(0, math.floor(y0 * sy)),
            min(width, math.ceil(x1 * sx)), min(height, math.ceil(y1 * sy)))


def seen_twice(manifest: dict) -> list[str]:
    """The lesions with two or more observations (runs of frames with a box) in a synth manifest."""
    return [lesion["unique_id"] for lesion in manifest["lesions"] if len(lesion["observations"]) >= 2]


def latency_summary(ms: list[float]) -> dict:
    if not ms:
        return {"n": 0, "p50_ms": None, "p95_ms": None, "max_ms": None}
    a = np.asarray(ms, float)
    return {"n": int(a.size), "p50_ms": round(float(np.percentile(a, 50)), 1),
            "p95_ms": round(float(np.percentile(a, 95)), 1), "max_ms": round(float(a.max()), 1)}


def parse_time(text: str | None) -> float | None:
    """A job row's timestamp as epoch seconds (the rows are UTC; a naive one is read as UTC)."""
    if not text:
        return None
    t = datetime.fromisoformat(text)
    return (t if t.tzinfo else t.replace(tzinfo=UTC)).timestamp()


def stage_rows(jobs: list[dict]) -> list[dict]:
    """One row per stage job (parts folded into their stage): wall seconds from the row's started_at
    to its finished_at, and for a fan-out stage the number of parts and their seconds summed."""
    parts: dict[int, list[dict]] = {}
    for j in jobs:
        if j.get("parent_id") is not None:
            parts.setdefault(j["parent_id"], []).append(j)
    rows = []
    for j in sorted(jobs, key=lambda j: j["id"]):
        if j.get("parent_id") is not None:
            continue
        start, end = parse_time(j.get("started_at")), parse_time(j.get("finished_at"))
        mine = parts.get(j["id"], [])
        spans = [parse_time(p["finished_at"]) - parse_time(p["started_at"]) for p in mine
                 if p.get("started_at") and p.get("finished_at")]
        rows.append({"stage": j["stage"], "status": j["status"], "attempts": j["attempts"],
                     "wall_s": round(end - start, 1) if start is not None and end is not None else None,
                     "parts": len(mine), "parts_s": round(sum(spans), 1) if spans else None,
                     "part_max_s": round(max(spans), 1) if spans else None})
    return rows


def jobs_span(jobs: list[dict]) -> tuple[float | None, float | None]:
    starts = [parse_time(j["started_at"]) for j in jobs if j.get("started_at")]
    ends = [parse_time(j["finished_at"]) for j in jobs if j.get("finished_at")]
    return (min(starts) if starts else None, max(ends) if ends else None)


def all_done(jobs: list[dict], required=STAGES) -> bool:
    """Every job finished and every required stage done at least once. A failed or cancelled job
    raises: the figures of a run that did not finish would mislead."""
    for j in jobs:
        if j["status"] in ("failed", "cancelled"):
            raise RuntimeError(f"job {j['id']} ({j['stage']}) {j['status']}: {j.get('error') or j.get('message')}")
    done = {j["stage"] for j in jobs if j["status"] == "done"}
    return all(j["status"] in TERMINAL for j in jobs) and set(required) <= done


def stage_done(jobs: list[dict], stage: str) -> bool:
    """A job of `stage` is done (the later stages may still run); a failed one raises."""
    for j in jobs:
        if j["stage"] == stage and j["status"] in ("failed", "cancelled"):
            raise RuntimeError(f"job {j['id']} ({stage}) {j['status']}: {j.get('error') or j.get('message')}")
    return any(j["stage"] == stage and j["status"] == "done" for j in jobs)


def running_stages(jobs: list[dict]) -> tuple[str, ...]:
    """The stages that have a job running now (a part counts for its stage: tracking.prompt -> tracking)."""
    return tuple(sorted({j["stage"].split(".")[0] for j in jobs if j["status"] == "running"}))


def format_table(rows: list[dict], cols: list[str]) -> str:
    text = [[str(c) for c in cols]] + [["" if r.get(c) is None else str(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(line[i]) for line in text) for i in range(len(cols))]
    return "\n".join("  ".join(v.ljust(w) if i == 0 else v.rjust(w)
                               for i, (v, w) in enumerate(zip(line, widths, strict=True))) for line in text)


# --- the procedure -----------------------------------------------------------------------------------


def _synth_dir(cache: Path, frames: int, lesions: int, seed: int) -> Path:
    w, h = RENDER_SIZE
    d = cache / f"synth-n{frames}-{w}x{h}-l{lesions}-s{seed}"
    if (d / "manifest.json").exists():  # generate writes the manifest last
        return d
    part = d.with_name(d.name + ".part")
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "app.cli", "synth", str(part), "--frames", str(frames),
                    "--size", f"{w}x{h}", "--lesions", str(lesions), "--seed", str(seed), "--workers",
                    str(max(1, min(4, os.cpu_count() or 1)))], check=True, cwd=ROOT)
    part.rename(d)
    print(f"rendered {d} in {time.perf_counter() - t:.0f} s", flush=True)
    return d


def _upscale(src: Path, dst: Path, size: tuple[int, int]) -> None:
    """The synth video at `size` through libx264 (every frame, the same timestamps)."""
    import av
    import cv2

    with av.open(str(src)) as inp, av.open(str(dst), "w") as out:
        stream_in = inp.streams.video[0]
        stream_in.thread_type = "AUTO"
        stream = out.add_stream("libx264", rate=stream_in.average_rate)
        stream.width, stream.height, stream.pix_fmt = size[0], size[1], "yuv420p"
        stream.options = {"crf": "18", "preset": "veryfast", "g": "50"}
        for frame in inp.decode(stream_in):
            rgb = cv2.resize(frame.to_ndarray(format="rgb24"), size, interpolation=cv2.INTER_LINEAR)
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def write_voc(truth, voc: Path, size: tuple[int, int], repeat: int = 1) -> None:
    """One VOC file per frame with the render's boxes scaled to `size`. Played `repeat` times, only the
    first render's files hold boxes (the later ones none, as frames without a lesion): the physician's
    boxes, and so the tracks, are those of one procedure with these lesions, not `repeat` times as many."""
    from app.synth import SynthConfig
    from app.synth.writer import VOC_PATTERN, voc_xml

    cfg = replace(SynthConfig.from_dict(truth.manifest["config"]), width=size[0], height=size[1])
    sx, sy = size[0] / truth.size[0], size[1] / truth.size[1]
    n = truth.frame_count
    for i in range(n):
        boxes = [(uid, scale_box(b, sx, sy, *size)) for uid, b in truth.boxes(i)]
        (voc / VOC_PATTERN.format(i)).write_text(voc_xml(cfg, i, boxes))
        for k in range(1, repeat):
            (voc / VOC_PATTERN.format(k * n + i)).write_text(voc_xml(cfg, k * n + i, []))


def ensure_procedure(cache: Path, frames: int, lesions: int, seed: int, min_seen_twice: int,
                     size: tuple[int, int] = SOURCE_SIZE, repeat: int = 1) -> Path:
    """video.mp4 at `size` and voc/ with the boxes scaled to it; built once, then read from the cache.
    With repeat > 1 the procedure is a render of frames / repeat frames played `repeat` times back to
    back (the encoded stream remuxed, the VOC files numbered on): the frames cost what they would in a
    long procedure, at a fraction of the render time."""
    from app.synth import load_truth

    if repeat < 1 or frames % repeat:
        raise SystemExit(f"--frames {frames} is not a whole number of --repeat {repeat} renders")
    out = cache / (f"proc-n{frames}-{size[0]}x{size[1]}-l{lesions}-s{seed}" + (f"-r{repeat}" if repeat > 1 else ""))
    if (out / "procedure.json").exists():
        return out
    src = _synth_dir(cache, frames // repeat, lesions, seed)
    truth = load_truth(src)
    twice = seen_twice(truth.manifest)
    if len(twice) < min_seen_twice:
        raise SystemExit(f"seed {seed}: only {len(twice)} of {lesions} lesions are seen twice ({twice}); "
                         f"at least {min_seen_twice} are needed: try another --seed")
    part = out.with_name(out.name + ".part")
    shutil.rmtree(part, ignore_errors=True)
    (part / "voc").mkdir(parents=True)
    t = time.perf_counter()
    _upscale(truth.video_path, part / "once.mp4", size)
    (repeat_video(part / "once.mp4", repeat) if repeat > 1 else part / "once.mp4").rename(part / "video.mp4")
    (part / "once.mp4").unlink(missing_ok=True)
    write_voc(truth, part / "voc", size, repeat)
    n = truth.frame_count
    (part / "procedure.json").write_text(json.dumps({
        "synth": str(src), "frames": n * repeat, "repeat": repeat, "boxes": "first render only", "size": list(size),
        "render_size": list(truth.size), "lesions": len(truth.manifest["lesions"]), "seen_twice": twice,
        "withdrawal_mm_per_frame": truth.manifest["path"]["withdrawal_mm_per_frame"],
        "colon_length_mm": truth.manifest["colon"]["length_mm"]}, indent=1))
    part.rename(out)
    print(f"upscaled to {out} in {time.perf_counter() - t:.0f} s", flush=True)
    return out


def decode_only_s(video: Path, stride: int = 1, width: int = WORK_WIDTH) -> float:
    from app.pipeline.video import iter_frames

    t = time.perf_counter()
    for _ in iter_frames(video, stride=stride, width=width):
        pass
    return time.perf_counter() - t


# --- processes -----------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def process_tree(pid: int) -> list[int]:
    """pid and its descendants, through every thread's children list."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                todo.extend(int(c) for c in (task / "children").read_text().split())
            except OSError:
                pass
    return out


def vm_hwm_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class PeakRss(threading.Thread):
    """The peak resident set (VmHWM) of every process in each role's tree, sampled every `interval` s so
    a child that exits before the end is counted too."""

    def __init__(self, roots: dict[str, list[int]], interval: float = 1.0):
        super().__init__(daemon=True)
        self.roots, self.interval, self.stop = roots, interval, threading.Event()
        self.peaks: dict[str, dict[int, float]] = {role: {} for role in roots}

    def sample(self) -> None:
        for role, pids in self.roots.items():
            for root in pids:
                for pid in process_tree(root):
                    mb = vm_hwm_mb(pid)
                    if mb is not None:
                        self.peaks[role][pid] = max(mb, self.peaks[role].get(pid, 0.0))

    def run(self) -> None:
        while not self.stop.wait(self.interval):
            self.sample()

    def result(self) -> dict:
        self.sample()
        return {role: {"peak_mb": round(max(p.values()), 0) if p else None, "processes": len(p)}
                for role, p in self.peaks.items()}


class System:
    """serve --no-worker and N worker processes on one data dir, for as long as the `with` lasts."""

    def __init__(self, work: Path, workers: int = 1, env: dict[str, str] | None = None):
        self.work, self.workers = work, workers
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("LESIONMAP_")}
        self.env.update({"LESIONMAP_DATA_DIR": str(work / "data"), "LESIONMAP_QUEUE_BACKEND": "sqlite", **(env or {})})
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.procs: dict[str, list[subprocess.Popen]] = {"serve": [], "worker": []}

    def _start(self, role: str, *args: str) -> None:
        log = (self.work / f"{role}{len(self.procs[role])}.log").open("w")
        self.procs[role].append(subprocess.Popen([sys.executable, "-m", "app.cli", *args], env=self.env, cwd=ROOT,
                                                 stdout=log, stderr=subprocess.STDOUT))

    def __enter__(self) -> System:
        import httpx

        made = subprocess.run([sys.executable, "-m", "app.cli", "createuser", EMAIL, "--password-stdin", "--name",
                               "Bench"], input=PASSWORD + "\n", text=True, env=self.env, cwd=ROOT, capture_output=True)
        if made.returncode:
            raise RuntimeError(f"lesionmap createuser failed: {made.stderr.strip()[-2000:]}")
        self._start("serve", "serve", "--no-worker", "--port", str(self.port))
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"{self.base}/health", timeout=5).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or self.procs["serve"][0].poll() is not None:
                raise RuntimeError(f"the server did not come up; see {self.work / 'serve0.log'}")
            time.sleep(0.3)
        for _ in range(self.workers):
            self._start("worker", "worker")
        return self

    def pids(self) -> dict[str, list[int]]:
        return {role: [p.pid for p in procs] for role, procs in self.procs.items()}

    def __exit__(self, *exc) -> None:
        for proc in self.procs["worker"] + self.procs["serve"]:
            proc.terminate()
        for proc in self.procs["worker"] + self.procs["serve"]:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def login(base: str):
    import httpx

    client = httpx.Client(base_url=base, timeout=600)
    r = client.post("/api/login", json={"email": EMAIL, "password": PASSWORD})
    r.raise_for_status()
    client.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return client


class Sampler(threading.Thread):
    """A reader of the procedure page while the worker is busy: frame, timeline and tracks in turn,
    `interval` seconds apart, each sample labelled with the stages running when it was sent."""

    def __init__(self, client, procedure_id: int, registry_count: int, busy, interval: float):
        super().__init__(daemon=True)
        self.client, self.busy, self.interval, self.stop = client, busy, interval, threading.Event()
        self.registry_count = registry_count
        self.urls = {"timeline": f"/api/procedures/{procedure_id}/topology/assignments",
                     "tracks": f"/api/procedures/{procedure_id}/tracks"}
        self.frame_url = f"/api/procedures/{procedure_id}/frames/{{}}.jpg"
        self.rng = random.Random(17)
        self.samples: list[dict] = []

    def once(self, endpoint: str, stages: tuple[str, ...]) -> None:
        url = (self.frame_url.format(self.rng.randrange(self.registry_count)) if endpoint == "frame"
               else self.urls[endpoint])
        t = time.perf_counter()
        r = self.client.get(url)
        self.samples.append({"endpoint": endpoint, "stages": stages, "status": r.status_code,
                             "ms": (time.perf_counter() - t) * 1000.0, "source": r.headers.get("x-frame-source")})

    def run(self) -> None:
        while not self.stop.is_set():
            stages = self.busy()
            if not stages:
                self.stop.wait(0.2)
                continue
            for endpoint in ENDPOINTS:
                self.once(endpoint, stages)
                if self.stop.wait(self.interval):
                    return

    def summary(self, idle: bool = False) -> dict:
        out = {}
        for endpoint in ENDPOINTS:
            mine = [s for s in self.samples if s["endpoint"] == endpoint and (not s["stages"]) == idle]
            ok = [s["ms"] for s in mine if s["status"] == 200]
            out[endpoint] = {**latency_summary(ok), "not_200": len(mine) - len(ok)}
        if not idle:  # the frame endpoint per running stage, and by what served it (the frame pack or a decode)
            frames = [s for s in self.samples if s["endpoint"] == "frame" and s["stages"] and s["status"] == 200]
            for stage in STAGES[1:]:  # the sampler starts when ingest is done
                ok = [s["ms"] for s in frames if stage in s["stages"]]
                out[f"frame during {stage}"] = {**latency_summary(ok), "not_200": None}
            for source in sorted({s["source"] for s in frames if s["source"]}):
                ok = [s["ms"] for s in frames if s["source"] == source]
                out[f"frame from {source}"] = {**latency_summary(ok), "not_200": None}
        return out


def _upload(client, video: Path) -> dict:
    size = video.stat().st_size
    upload = client.post("/api/uploads", json={"filename": video.name, "size": size, "name": "bench procedure"})
    upload.raise_for_status()
    uid, offset = upload.json()["id"], 0
    with video.open("rb") as f:
        while offset < size:
            f.seek(offset)
            chunk = f.read(CHUNK)
            r = client.put(f"/api/uploads/{uid}", content=chunk, headers={
                "Content-Range": f"bytes {offset}-{offset + len(chunk) - 1}/{size}",
                "Content-Type": "application/octet-stream"})
            r.raise_for_status()
            offset = r.json()["offset"]  # where the server says it is: a resumed upload goes on from there
    r = client.post(f"/api/uploads/{uid}/complete")
    r.raise_for_status()
    return r.json()


PAGE_ENDPOINTS = ("", "/topology", "/topology/nodes", "/topology/growth", "/topology/assignments",
                  "/topology/revisits?limit=5000", "/tracks", "/prompts", "/jobs", "/identity", "/lesions",
                  "/identity/queue", "/identity/pairs", "/identity/decisions")


_LINE = re.compile(r":\d+\)$")


def profile_summary(raw: str, top: int = 20) -> list[dict]:
    """py-spy's raw (collapsed) stacks, one `frame;frame;... count` a line, as the functions with the
    most samples: inclusive (on the stack) and self (innermost), as shares of all samples."""
    inclusive: dict[str, int] = {}
    own: dict[str, int] = {}
    total = 0
    for line in raw.splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        n = int(count)
        total += n
        # One entry per function: py-spy names the line each frame is on, which moves within a function.
        frames = [_LINE.sub(")", f) for f in stack.split(";") if not f.startswith(("process ", "thread "))]
        for f in set(frames):
            inclusive[f] = inclusive.get(f, 0) + n
        if frames:
            own[frames[-1]] = own.get(frames[-1], 0) + n
    rows = [{"function": f, "inclusive": round(n / total, 3), "self": round(own.get(f, 0) / total, 3)}
            for f, n in inclusive.items()] if total else []
    return sorted(rows, key=lambda r: (-r["inclusive"], -r["self"]))[:top]


def _profilers(pids: list[int], out: Path) -> list[subprocess.Popen]:
    """py-spy on each worker for as long as it lives (it writes when the worker exits)."""
    beside = Path(sys.executable).with_name("py-spy")  # pip puts it beside the interpreter
    spy = shutil.which("py-spy") or (str(beside) if beside.exists() else None)
    if spy is None:
        raise SystemExit("--profile needs py-spy (pip install py-spy)")
    out.mkdir(parents=True, exist_ok=True)
    return [subprocess.Popen([spy, "record", "--pid", str(pid), "--rate", "20", "--nonblocking", "--subprocesses",
                              "--format", "raw", "--output", str(out / f"worker{i}.txt")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i, pid in enumerate(pids)]


def run_procedure(proc: Path, work: Path, workers: int = 1, env: dict[str, str] | None = None,
                  sample_interval: float | None = 1.0, timeout_s: float = 6 * 3600, poll_s: float = 0.5,
                  profile: Path | None = None) -> dict:
    """The server path on one procedure; returns the figures."""
    video, voc = proc / "video.mp4", sorted((proc / "voc").glob("*.xml"))
    spies: list[subprocess.Popen] = []
    with System(work, workers, env) as system:
        rss = PeakRss(system.pids())
        rss.start()
        if profile:
            spies = _profilers(system.pids()["worker"], profile)
        client = login(system.base)
        state = {"running": ()}
        t0 = time.time()
        created = _upload(client, video)
        upload_s = time.time() - t0
        pid = created["procedure"]["id"]
        sampler: Sampler | None = None
        deadline = time.monotonic() + timeout_s
        voc_s = tracking_sent = prompts = None

        def poll() -> list[dict]:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the stages did not finish in {timeout_s:.0f} s")
            time.sleep(poll_s)
            jobs = client.get(f"/api/procedures/{pid}/jobs").json()["data"]
            state["running"] = running_stages(jobs)
            return jobs

        while not stage_done(poll(), "ingest"):
            pass
        info = client.get(f"/api/procedures/{pid}").json()
        registry_count = -(-info["frame_count"] // info["stride"])
        if sample_interval:
            sampler = Sampler(login(system.base), pid, registry_count, lambda: state["running"], sample_interval)
            sampler.start()
        t = time.time()
        files = [("files", (p.name, p.read_bytes(), "application/xml")) for p in voc]
        r = client.post(f"/api/procedures/{pid}/prompts/voc", files=files)
        r.raise_for_status()
        voc_s, prompts = time.time() - t, r.json()["prompts_created"]
        r = client.post(f"/api/procedures/{pid}/tracking", json={})
        r.raise_for_status()
        tracking_sent = time.time()
        while not all_done(jobs := poll()):
            pass
        first_start, last_end = jobs_span(jobs)
        if sampler:
            sampler.stop.set()
            sampler.join()
        t = time.time()
        record = client.get(f"/api/procedures/{pid}/record")
        record.raise_for_status()
        export_s = time.time() - t
        page = {}
        for path in PAGE_ENDPOINTS:
            t = time.perf_counter()
            r = client.get(f"/api/procedures/{pid}{path}")
            page[path or "/"] = {"status": r.status_code, "ms": round((time.perf_counter() - t) * 1000, 1),
                                 "kb": round(len(r.content) / 1024, 1)}
        t = time.perf_counter()
        html = client.get(f"/procedures/{pid}")
        page["page html"] = {"status": html.status_code, "ms": round((time.perf_counter() - t) * 1000, 1),
                             "kb": round(len(html.content) / 1024, 1)}
        tracks = client.get(f"/api/procedures/{pid}/tracks").json()
        for kind in ("", "/local3d"):
            ms = []
            for tr in tracks:
                t = time.perf_counter()
                r = client.get(f"/api/tracks/{tr['id']}{kind}")
                ms.append((time.perf_counter() - t) * 1000)
            page[f"/api/tracks/ID{kind} (each track)"] = {"status": "", **latency_summary(ms)}
        if sampler:  # the same reader with nobody else busy, for comparison
            for _ in range(20):
                for endpoint in ENDPOINTS:
                    sampler.once(endpoint, ())
        peaks = rss.result()
        rss.stop.set()
    for spy in spies:
        try:
            spy.wait(timeout=120)
        except subprocess.TimeoutExpired:
            spy.kill()
    doc = record.json()
    return {
        "workers": workers, "procedure_id": pid, "frames": info["frame_count"], "stride": info["stride"],
        "upload_s": round(upload_s, 1), "voc_files": len(voc), "voc_import_s": round(voc_s, 1),
        "prompts": prompts, "tracks": len(tracks), "lesions_in_record": len(doc.get("lesions", [])),
        "record_kb": round(len(record.content) / 1024, 1), "export_s": round(export_s, 2),
        "whole_s": round(last_end - t0, 1), "stages_span_s": round(last_end - first_start, 1),
        "tracking_requested_after_s": round(tracking_sent - t0, 1),
        "stages": stage_rows(jobs), "peak_rss": peaks, "page": page,
        "latency_busy": sampler.summary() if sampler else None,
        "latency_idle": sampler.summary(idle=True) if sampler else None,
        "sample_interval_s": sample_interval, "jobs": jobs,
        "profile": {p.name: profile_summary(p.read_text()) for p in sorted(profile.glob("worker*.txt"))}
        if profile else None,
    }


# --- scale-out ---------------------------------------------------------------------------------------------


def scaleout_env(workers: int, tag: str) -> dict[str, str]:
    """A fresh database on the loopback PostgreSQL and a Redis database of its own for one run."""
    import psycopg

    base = os.environ["LESIONMAP_TEST_DATABASE_URL"]
    name = f"bench_{tag}_w{workers}"
    with psycopg.connect(base.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}"')
        conn.execute(f'CREATE DATABASE "{name}"')
    redis = os.environ["LESIONMAP_TEST_REDIS_URL"].rsplit("/", 1)[0]
    return {"LESIONMAP_DATABASE_URL": base.rsplit("/", 1)[0] + "/" + name, "LESIONMAP_QUEUE_BACKEND": "redis",
            "LESIONMAP_REDIS_URL": f"{redis}/{workers}"}


# --- report ----------------------------------------------------------------------------------------------------


def report(fig: dict) -> str:
    run = fig["sqlite"]
    lines = [f"machine: {fig['machine']}", f"load average before / after: {fig['load_before']} / {fig['load_after']}",
             f"procedure: {fig['procedure']}", *([f"settings: {fig['settings']}"] if fig.get("settings") else []), ""]
    whole = run["whole_s"]
    rows = [{"what": k, "value": v} for k, v in (
        ("source", f"{fig['size']}, {run['frames']} frames, stride {run['stride']}, {fig['video_mb']} MB"),
        ("lesions (seen twice per render)", f"{fig['lesions']} ({fig['seen_twice']})"),
        ("render played back to back (times)", fig["repeat"]),
        ("decode-only, every frame at 320 px (s)", fig["decode_only_s"]),
        ("decode-only, registry frames only (s)", fig["decode_only_registry_s"]),
        ("upload, resumable 8 MiB chunks (s)", run["upload_s"]),
        ("VOC import (s; files -> prompts)", f"{run['voc_import_s']} ({run['voc_files']} -> {run['prompts']})"),
        ("whole: upload start -> last job done (s)", whole),
        ("whole / decode-only", fig["whole_vs_decode"]),
        ("record export (s, kB)", f"{run['export_s']}, {run['record_kb']}"),
        ("tracks / lesions in the record", f"{run['tracks']} / {run['lesions_in_record']}"),
        *((f"peak RSS {role} (MB, processes)", f"{p['peak_mb']} ({p['processes']})")
          for role, p in run["peak_rss"].items()))]
    lines += [format_table(rows, ["what", "value"]), ""]
    stages = [{**s, "share_of_whole": round(s["wall_s"] / whole, 3) if s["wall_s"] else None} for s in run["stages"]]
    lines += ["stages (job rows):", format_table(stages, ["stage", "status", "wall_s", "parts", "parts_s", "part_max_s",
                                                          "share_of_whole"]), ""]
    for key, title in (("latency_busy", "API latency while a job runs"), ("latency_idle", "API latency, worker idle")):
        if run.get(key):
            lat = [{"endpoint": k, **v} for k, v in run[key].items()]
            lines += [f"{title} (client side, one request each {run['sample_interval_s']} s):",
                      format_table(lat, ["endpoint", "n", "p50_ms", "p95_ms", "max_ms", "not_200"]), ""]
    lines += ["procedure page data endpoints, once each after the run:",
              format_table([{"endpoint": k, **v} for k, v in run["page"].items()],
                           ["endpoint", "status", "ms", "kb", "n", "p50_ms", "p95_ms"]), ""]
    for name, rows in (run.get("profile") or {}).items():
        lines += [f"py-spy, {name} (shares of all samples):", format_table(rows, ["function", "inclusive", "self"]), ""]
    if fig.get("scaleout"):
        rows = [{"run": f"PostgreSQL + Redis, {r['workers']} worker(s)", "whole_s": r["whole_s"],
                 **{s["stage"]: s["wall_s"] for s in r["stages"]},
                 "tracks": r["tracks"], "lesions": r["lesions_in_record"]} for r in fig["scaleout"]]
        rows.insert(0, {"run": "SQLite, 1 worker (above)", "whole_s": whole,
                        **{s["stage"]: s["wall_s"] for s in run["stages"]}, "tracks": run["tracks"],
                        "lesions": run["lesions_in_record"]})
        lines += [f"scale-out ({fig['scaleout_frames']} frames, no latency sampler):",
                  format_table(rows, ["run", "whole_s", *STAGES, "tracks", "lesions"])]
    return "\n".join(lines)


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=45000)
    ap.add_argument("--lesions", type=int, default=6)
    ap.add_argument("--min-seen-twice", type=int, default=5, help="refuse a procedure with fewer lesions seen twice")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=1,
                    help="render --frames / REPEAT frames and play them REPEAT times back to back")
    ap.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "lesionmap" / "bench_procedure")
    ap.add_argument("--work", type=Path, help="keep the run's data dirs and logs here (default: a temp dir)")
    ap.add_argument("--sample-interval", type=float, default=1.0,
                    help="seconds between the latency sampler's requests (0: no sampler)")
    ap.add_argument("--scaleout", action="store_true",
                    help="also 1 and 2 workers on PostgreSQL + Redis (scripts/pg-redis.sh starts them)")
    ap.add_argument("--scaleout-frames", type=int, help="procedure length for --scaleout (default: --frames)")
    ap.add_argument("--profile", type=Path, help="record the worker with py-spy into this folder (perturbs the timing)")
    ap.add_argument("--timeout", type=float, default=6 * 3600, help="seconds the stages may take per run")
    ap.add_argument("--json", type=Path, help="write the figures here too")
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                    help="a LESIONMAP_ setting for the server and workers, e.g. FRAME_PACK=false (repeatable)")
    args = ap.parse_args(argv)
    try:
        settings = {f"LESIONMAP_{k.upper().removeprefix('LESIONMAP_')}": v
                    for k, v in (item.split("=", 1) for item in args.setting)}
    except ValueError:
        ap.error("--setting takes NAME=VALUE")
    if args.scaleout and "LESIONMAP_TEST_DATABASE_URL" not in os.environ:
        # Run this whole benchmark again with the servers up for as long as it lasts.
        own = argv if argv is not None else sys.argv[1:]
        return subprocess.run(["bash", str(ROOT / "scripts" / "pg-redis.sh"), sys.executable, __file__, *own]).returncode

    proc = ensure_procedure(args.cache, args.frames, args.lesions, args.seed, args.min_seen_twice, repeat=args.repeat)
    meta = json.loads((proc / "procedure.json").read_text())
    video = proc / "video.mp4"
    work = args.work or Path(tempfile.mkdtemp(prefix="lesionmap-bench-procedure-"))
    work.mkdir(parents=True, exist_ok=True)
    fig = {"machine": machine(), "load_before": _load(), "procedure": str(proc), "size": "x".join(map(str, meta["size"])),
           "video_mb": round(video.stat().st_size / 2**20, 1), "lesions": meta["lesions"],
           "seen_twice": len(meta["seen_twice"]), "repeat": meta.get("repeat", 1), "commit": _commit()}
    print(f"decode-only of {video} ...", flush=True)
    fig["decode_only_s"] = round(decode_only_s(video), 1)
    fig["decode_only_registry_s"] = round(decode_only_s(video, stride=choose_stride(meta["frames"])), 1)
    print(f"the server path (SQLite, 1 worker; logs under {work}) ...", flush=True)
    fig["settings"] = settings
    fig["sqlite"] = run_procedure(proc, work / "sqlite", env=settings, sample_interval=args.sample_interval or None,
                                  timeout_s=args.timeout, profile=args.profile)
    fig["whole_vs_decode"] = round(fig["sqlite"]["whole_s"] / fig["decode_only_s"], 2)
    if args.json:  # kept if a scale-out run fails
        args.json.write_text(json.dumps(fig, indent=1))
    if args.scaleout:
        frames = args.scaleout_frames or args.frames
        sproc = proc if frames == args.frames else ensure_procedure(args.cache, frames, args.lesions, args.seed,
                                                                     args.min_seen_twice)  # one render, no repeat
        fig["scaleout_frames"] = frames
        fig["scaleout"] = []
        for n in (1, 2):
            print(f"PostgreSQL + Redis, {n} worker(s) ...", flush=True)
            fig["scaleout"].append(run_procedure(sproc, work / f"pg-w{n}", workers=n,
                                                 env={**settings, **scaleout_env(n, str(os.getpid()))},
                                                 sample_interval=None,
                                                 timeout_s=args.timeout))
    fig["load_after"] = _load()
    print(f"commit {fig['commit']}")
    print(report(fig))
    if args.json:
        args.json.write_text(json.dumps(fig, indent=1))
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def _commit() -> str:
    out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


if __name__ == "__main__":
    raise SystemExit(main())
