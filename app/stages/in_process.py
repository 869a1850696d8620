"""`lesionmap analyze`: the stage table that the workers run through the queue, run here one stage
after another in this process, into a run directory (no database, no queue). A fanned-out stage's
parts run one after another too, then its join. Then the lesion record and a validation report."""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app import __version__
from app.core.config import Settings
from app.engines.load import load_engine
from app.media.thumbnails import frame_outline
from app.pipeline.record import build_record, config_hash, validate_record
from app.pipeline.tracking.prompts import Prompt, load_prompt_file, load_voc_dir, seed_prompts
from app.stages import PART_STAGES, PIPELINE, PROPOSALS, STAGES, Part, Stage
from app.stages.correction import STAGE as CORRECTION
from app.stores.run_dir import RunDirStore
from app.stores.run_dir_corrections import load_keyframe_file

Report = Callable[[str, float, str], None]
# Which stage's engine each record role names.
ROLES = {"descriptor": "topology", "tracker": "tracking", "depth": "local3d", "embedder": "identity"}


@dataclass
class LocalContext:
    """A stage's context in this process: progress goes to `report`; nothing cancels it but Ctrl-C."""

    stage: str
    params: dict[str, Any]
    settings: Settings
    store: RunDirStore
    report: Report
    job_id: int
    parent_id: int | None = None
    share: tuple[float, float] = (0.0, 1.0)  # a part's slice of its stage's progress
    engine: tuple[str, str] | None = None
    keys: list[int] = field(default_factory=list)

    def progress(self, fraction: float, message: str = "") -> None:
        start, width = self.share
        self.report(self.stage, start + width * min(max(float(fraction), 0.0), 1.0), message)

    def cancelled(self) -> bool:
        return False

    def check_cancel(self) -> None:
        return None

    def set_engine(self, name: str, version: str) -> None:
        self.engine = (name, version)

    def store_of(self, procedure_id: int) -> RunDirStore:
        """`analyze` holds one run directory: examinations are linked on the server, where each is a procedure."""
        raise ValueError(f"lesionmap analyze runs one procedure, not procedure {procedure_id} beside it: link "
                         "examinations on the server (POST /api/patients/{id}/links)")

    def part_keys(self) -> list[int]:
        return list(self.keys)


def run_stage(stage: Stage, store: RunDirStore, settings: Settings, report: Report, ids: Iterator[int],
              params: dict[str, Any] | None = None) -> tuple[str, str] | None:
    """One stage (its parts, then its join, where it fans out); returns the engine it named."""
    ctx = LocalContext(stage.name, params or {}, settings, store, report, job_id=next(ids))
    if stage.parts is None:
        stage.run(ctx)
        return ctx.engine
    parts = stage.parts(ctx)
    done = []
    for i, part_params in enumerate(parts):
        part = LocalContext(stage.name, part_params, settings, store, report, job_id=next(ids),
                            parent_id=ctx.job_id, share=(i / len(parts), 1 / len(parts)))
        PART_STAGES[stage.part].run(part)
        done.append(Part(part.job_id, part_params, *(part.engine or (None, None))))
    ctx.keys = [p.job_id for p in done]
    if done:
        stage.join(ctx, done)
    return ctx.engine


def load_prompts(facts: Any, prompts: Path | None, voc: Path | None) -> list[Prompt]:
    size = dict(width=facts.width, height=facts.height, frame_count=facts.frame_count)
    if prompts is not None:
        return load_prompt_file(prompts, **size)
    if voc is not None:
        return seed_prompts(load_voc_dir(voc, **size), width=facts.width, height=facts.height)
    return []


def analyze(video: Path, out: Path, settings: Settings, report: Report, done: Callable[[str, float], None],
            prompts: Path | None = None, voc: Path | None = None, propose: bool = False,
            keyframes: Path | None = None) -> dict[str, Any]:
    """Run every stage on `video`, write the run directory `out`, return the record. `propose`: the
    sightings search too, after the pipeline (proposals.json; a headless run accepts none of them)."""
    started = datetime.now(UTC)
    store = RunDirStore(out, video, settings)
    ids = itertools.count(1)
    stage_times: dict[str, float] = {}
    engines: dict[str, tuple[str, str] | None] = {}
    prompt_count = 0
    for stage in [*PIPELINE, PROPOSALS] if propose else PIPELINE:
        t0 = time.perf_counter()
        engines[stage.name] = run_stage(stage, store, settings, report, ids)
        if stage.name == "ingest":
            loaded = load_prompts(store.facts(), prompts, voc)
            store.add_prompts(loaded)
            prompt_count = len(loaded)
        stage_times[stage.name] = round(time.perf_counter() - t0, 3)
        done(stage.name, stage_times[stage.name])
    if keyframes is not None:
        _correct(store, settings, report, done, ids, keyframes, stage_times)

    t0 = time.perf_counter()
    docs = store.documents()
    ingest, topology, tracks = docs["ingest"], docs["topology"], docs["tracks"]["tracks"]
    clouds, identity = docs["local3d"]["clouds"], docs["identity"]
    snapshot = settings.snapshot()
    procedure = {k: ingest[k] for k in ("name", "video_sha256", "fps", "frames", "stride", "width", "height",
                                        "duration_s")}
    timestamps = store.timestamps
    record = build_record(
        procedure=procedure,
        provenance={"run_id": f"{config_hash(snapshot)[:12]}-{ingest['video_sha256'][:12]}", "source": "analyze",
                    "config": snapshot, "config_hash": config_hash(snapshot),
                    "engines": {role: _engine(engines.get(stage), role, settings) for role, stage in ROLES.items()},
                    "code_version": __version__, "created_at": datetime.now(UTC).isoformat(),
                    "started_at": started.isoformat(), "stage_times": stage_times},
        topology=topology, tracks=tracks, clouds={c["track_id"]: c for c in clouds},
        pairs=identity["pairs"], lesions=identity["lesions"], decisions=[],
        images=_representative_images(store, tracks),
        time_of=lambda f: float(timestamps[min(f, len(timestamps) - 1)]))
    (out / "record.json").write_text(_json(record))
    problems = validate_record(record)
    visible = [t for t in tracks if t["first"] is not None]
    (out / "validation.json").write_text(_json({
        "record_schema_problems": problems,
        "valid": not problems,
        "counts": {"registry_frames": topology["registry"]["size"], "nodes": len(topology["nodes"]),
                   "prompts": prompt_count, "tracks": len(tracks), "tracks_without_frames": len(tracks) - len(visible),
                   "clouds": len(clouds), "pairs": len(identity["pairs"]), "lesions": len(identity["lesions"])},
    }))
    stage_times["record"] = round(time.perf_counter() - t0, 3)
    done("record", stage_times["record"])
    if problems:
        raise ValueError("the record does not match its schema (see validation.json):\n  " + "\n  ".join(problems))
    return record


def _correct(store: RunDirStore, settings: Settings, report: Report, done: Callable[[str, float], None],
             ids: Iterator[int], keyframes: Path, stage_times: dict[str, float]) -> None:
    """The file's keyframes through the correction stage, then what its `then` names (Layer 3 for the
    corrected tracks, Layer 4), as the queue runs them after a physician's correction."""
    t0 = time.perf_counter()
    store.queue_keyframes(load_keyframe_file(keyframes))
    ctx = LocalContext(CORRECTION.name, {}, settings, store, report, job_id=next(ids))
    CORRECTION.run(ctx)
    for name, params in CORRECTION.then(ctx):
        run_stage(STAGES[name], store, settings, report, ids, params)
    stage_times[CORRECTION.name] = round(time.perf_counter() - t0, 3)
    done(CORRECTION.name, stage_times[CORRECTION.name])


def _json(doc: Any) -> str:
    return json.dumps(doc, indent=1, sort_keys=False)


def _engine(reported: tuple[str, str] | None, role: str, settings: Settings) -> dict[str, str]:
    """The engine a stage named; where it named none (nothing to do), the one it would have used."""
    if reported is None:
        engine = load_engine(role, settings)
        return {"name": str(engine.name), "version": str(engine.version)}
    return {"name": reported[0], "version": reported[1]}


def _representative_images(store: RunDirStore, tracks: list[dict[str, Any]]) -> dict[int, str]:
    images: dict[int, str] = {}
    (store.out / "images").mkdir(exist_ok=True)
    for doc in tracks:
        rep = doc["representative"]
        row = next((f for f in doc["frames"] if f["frame"] == rep), None)
        if row is None:
            continue
        name = f"images/track_{doc['id']}_frame_{rep}.jpg"
        (store.out / name).write_bytes(frame_outline(store.video_path(), rep, tuple(row["box"]),
                                                     store.masks(doc["id"])["frames"].get(str(rep))))
        images[doc["id"]] = name
    return images
