"""`lesionmap analyze`: every stage headless, from a video to a run directory (no database, no queue).

The same pure stages and linking functions as the workers, in the same order: ingest, topology,
tracks (from a prompt file or VOC directory), local 3D, identity, record. The run directory keeps
the config snapshot and a validation report, so one config file reproduces the run."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app import __version__
from app.core.config import Settings
from app.engines.base import verifier_of
from app.engines.load import load_engine
from app.media.thumbnails import outline_jpeg
from app.pipeline.assemble import (
    FrameBox,
    identity_input,
    local3d_inputs,
    quality_with_local3d,
    registry_nodes,
    write_cloud_dir,
)
from app.pipeline.identity import IdentityParams, apply_decisions, score_tracks
from app.pipeline.linking import FrameNodes, node_context
from app.pipeline.local3d import default_intrinsics, reconstruct_track
from app.pipeline.record import build_record, config_hash, validate_record
from app.pipeline.topology import TopologyParams, run_topology
from app.pipeline.tracking import track_prompt
from app.pipeline.tracking.prompts import Prompt, load_prompt_file, load_voc_dir, seed_prompts
from app.pipeline.video import VideoFrames, scan
from app.services.uploads import sha256_of

Log = Callable[[str], None]


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _write_json(path: Path, doc: Any) -> None:
    path.write_text(json.dumps(doc, indent=1, sort_keys=False))


def load_prompts(video_info: Any, prompts: Path | None, voc: Path | None) -> list[Prompt]:
    size = dict(width=video_info.width, height=video_info.height, frame_count=video_info.frame_count)
    if prompts is not None:
        return load_prompt_file(prompts, **size)
    if voc is not None:
        return seed_prompts(load_voc_dir(voc, **size), width=video_info.width, height=video_info.height)
    return []


def _frame_boxes(track_doc: dict[str, Any], masks: dict[str, Any]) -> list[FrameBox]:
    return [FrameBox(f["frame"], tuple(f["box"]), f["outside"], masks.get(str(f["frame"])))
            for f in track_doc["frames"]]


def analyze(video: Path, out: Path, settings: Settings, prompts: Path | None = None, voc: Path | None = None,
            log: Log = _stderr) -> dict[str, Any]:
    """Run every stage on `video`, write the run directory `out`, return the record."""
    started = datetime.now(UTC)
    out.mkdir(parents=True, exist_ok=True)
    snapshot = settings.snapshot()
    _write_json(out / "config.json", {"settings": snapshot, "hash": config_hash(snapshot)})
    stage_times: dict[str, float] = {}

    def timed(name: str, t0: float) -> None:
        stage_times[name] = round(time.perf_counter() - t0, 3)
        log(f"[{name}] done in {stage_times[name]:.1f} s")

    t0 = time.perf_counter()
    info, timestamps = scan(video)
    stride = settings.stride_for(info.frame_count)
    sha = sha256_of(video)
    prompt_list = load_prompts(info, prompts, voc)
    procedure = {"name": video.name, "video_sha256": sha, "fps": info.fps, "frames": info.frame_count,
                 "stride": stride, "width": info.width, "height": info.height,
                 "duration_s": round(info.frame_count / info.fps, 3)}
    _write_json(out / "ingest.json", {**procedure, "codec": info.codec, "prompts": len(prompt_list)})
    timed("ingest", t0)

    t0 = time.perf_counter()
    descriptor = load_engine("descriptor", settings)
    params = replace(TopologyParams.from_settings(settings), stride=stride)
    topology = run_topology(video, params, descriptor,
                            progress=lambda f, m: log(f"[topology] {100 * f:5.1f}% {m}"))
    topology.save(out)
    topology_doc = topology.to_json()
    frame_nodes = FrameNodes.from_topology(topology_doc)
    timed("topology", t0)

    t0 = time.perf_counter()
    tracker = load_engine("tracker", settings)
    track_docs, mask_docs = [], {}
    (out / "masks").mkdir(exist_ok=True)
    for i, prompt in enumerate(prompt_list, start=1):
        log(f"[tracks] prompt {i} of {len(prompt_list)} at frame {prompt.frame}")
        track = track_prompt(video, prompt, tracker, stride=stride)
        track.nodes = node_context(frame_nodes, [f.frame for f in track.tracked])
        track_docs.append(track.to_json(i))
        mask_docs[i] = track.masks_json()
        _write_json(out / "masks" / f"track_{i}.json", mask_docs[i])
    timed("tracks", t0)

    t0 = time.perf_counter()
    depth = load_engine("depth", settings)
    clouds: list[dict[str, Any]] = []
    for doc in track_docs:
        if not any(not f["outside"] for f in doc["frames"]):
            continue
        log(f"[local3d] track {doc['id']}")
        frames, masks, rep, indices = local3d_inputs(video, _frame_boxes(doc, mask_docs[doc["id"]]["frames"]),
                                                     doc["representative"], settings.local3d_max_frames)
        cloud = reconstruct_track(frames, masks, default_intrinsics(info.width, info.height), depth, rep, indices)
        ply, viser = write_cloud_dir(cloud, out / "local3d" / f"track_{doc['id']}")
        summary = cloud.summary()
        doc["quality"] = quality_with_local3d(doc["quality"], summary)
        clouds.append({"track_id": doc["id"], **summary, "ply": str(ply.relative_to(out)),
                       "viser": str(viser.relative_to(out))})
    _write_json(out / "tracks.json", {"stride": stride, "tracks": track_docs})
    _write_json(out / "local3d.json", {"clouds": clouds})
    timed("local3d", t0)

    t0 = time.perf_counter()
    embedder = load_engine("embedder", settings)
    id_params = IdentityParams.from_settings(settings)
    visible = [d for d in track_docs if d["first"] is not None]
    nodes = registry_nodes(topology_doc)
    with VideoFrames(video) as frames_source:
        inputs = [identity_input(frames_source, d["id"], _frame_boxes(d, mask_docs[d["id"]]["frames"]),
                                 d["representative"], nodes, stride) for d in visible]
    verifier = verifier_of(embedder)
    pairs = score_tracks(inputs, embedder, id_params, verifier, stride=stride, fps=info.fps) if len(inputs) > 1 else []
    clustering, queue = apply_decisions([d["id"] for d in visible], pairs, id_params)
    identity_doc = {"params": id_params.to_dict(), "engine": embedder.info(),
                    "pairs": [p.to_dict() for p in pairs], "lesions": [les.to_dict() for les in clustering.lesions],
                    "blocked": clustering.blocked, "queue": [it.to_dict() for it in queue]}
    _write_json(out / "identity.json", identity_doc)
    timed("identity", t0)

    t0 = time.perf_counter()
    images = _representative_images(video, out, track_docs, mask_docs)
    record = build_record(
        procedure=procedure,
        provenance={"run_id": f"{config_hash(snapshot)[:12]}-{sha[:12]}", "source": "analyze", "config": snapshot,
                    "config_hash": config_hash(snapshot),
                    "engines": {"descriptor": _engine(descriptor), "tracker": _engine(tracker),
                                "depth": _engine(depth), "embedder": _engine(embedder)},
                    "code_version": __version__, "created_at": datetime.now(UTC).isoformat(),
                    "started_at": started.isoformat(), "stage_times": stage_times},
        topology=topology_doc, tracks=track_docs, clouds={c["track_id"]: c for c in clouds},
        pairs=identity_doc["pairs"], lesions=identity_doc["lesions"], decisions=[], images=images,
        time_of=lambda f: float(timestamps[min(f, len(timestamps) - 1)]))
    _write_json(out / "record.json", record)
    problems = validate_record(record)
    _write_json(out / "validation.json", {
        "record_schema_problems": problems,
        "valid": not problems,
        "counts": {"registry_frames": topology_doc["registry"]["size"], "nodes": len(topology_doc["nodes"]),
                   "prompts": len(prompt_list), "tracks": len(track_docs),
                   "tracks_without_frames": len(track_docs) - len(visible), "clouds": len(clouds),
                   "pairs": len(pairs), "lesions": len(clustering.lesions)},
    })
    timed("record", t0)
    if problems:
        raise ValueError("the record does not match its schema (see validation.json):\n  " + "\n  ".join(problems))
    return record


def _engine(engine: Any) -> dict[str, str]:
    return {"name": str(engine.name), "version": str(engine.version)}


def _representative_images(video: Path, out: Path, track_docs: list[dict], mask_docs: dict) -> dict[int, str]:
    from app.pipeline.tracking.masks import rle_decode

    images: dict[int, str] = {}
    (out / "images").mkdir(exist_ok=True)
    with VideoFrames(video) as source:
        for doc in track_docs:
            rep = doc["representative"]
            row = next((f for f in doc["frames"] if f["frame"] == rep), None)
            if row is None:
                continue
            rgb = next(iter(source.frames(rep, rep + 1)))[1]
            rle = mask_docs[doc["id"]]["frames"].get(str(rep))
            name = f"images/track_{doc['id']}_frame_{rep}.jpg"
            (out / name).write_bytes(outline_jpeg(rgb, tuple(row["box"]), None if rle is None else rle_decode(rle)))
            images[doc["id"]] = name
    return images
