"""The lesion record: what the physician takes away. Built from plain layer documents, so that the
API export (from the database) and `lesionmap analyze` (from its run directory) produce the same JSON.

Versioned by RECORD_SCHEMA; described by app/schemas/record.schema.json."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.pipeline.tracking.track import lost_frames

RECORD_SCHEMA = "lesionmap.record/1"
SCHEMA_PATH = Path(__file__).resolve().parent.parent / "schemas" / "record.schema.json"
SCALE_NOTE = ("Local 3D is relative scale (monocular reconstruction): units are such that the lesion's "
              "median depth in the representative frame is 1.0; nothing is millimetres.")


def config_hash(snapshot: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(snapshot, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def topology_summary(doc: dict[str, Any] | None) -> dict[str, Any] | None:
    if doc is None:
        return None
    return {
        "node_count": len(doc["nodes"]),
        "rejected_proto_nodes": len(doc["rejected"]),
        "entry_cut": doc["entry_cut"],
        "adopted_variant": doc["adopted_variant"],
        "variant_table": doc["variant_table"],
        "nodes": [{"id": n["id"], "first_frame": n["first_frame"], "last_frame": n["last_frame"],
                   "key_frame": n["view_frames"][len(n["view_frames"]) // 2]} for n in doc["nodes"]],
    }


# What a track entry keeps of its prompt and engine: what both stores hold. A VOC prompt's unique_id
# (in REAL-Colon, the annotators' lesion id) stays out: ground truth never rides in a record. A prompt
# an accepted sighting proposal made says so in `proposal` (who accepted it, when, with what score).
PROMPT_KEYS = ("id", "frame", "box", "label", "source", "proposal")
ENGINE_KEYS = ("name", "version")


def _intervals(frames: list[int], stride: int) -> list[list[int]]:
    """Runs of consecutive visible frames (on the stride grid) as [first, last] video frames."""
    out: list[list[int]] = []
    for f in sorted(frames):
        if out and f - out[-1][1] <= stride:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out


def _origins(track: dict[str, Any], stride: int) -> list[dict[str, Any]]:
    """Runs {first, last, origin} of the tracked frames. A frame without one came from the tracker
    (the prompt's own frame from the prompt): rows written before origins were kept say nothing."""
    prompt = (track.get("prompt") or {}).get("frame")
    out: list[dict[str, Any]] = []
    for f in track["frames"]:
        if f["outside"]:
            continue
        origin = f.get("origin") or "propagated"
        if origin == "propagated" and f["frame"] == prompt:
            origin = "prompt"
        if out and out[-1]["origin"] == origin and f["frame"] - out[-1]["last"] <= stride:
            out[-1]["last"] = f["frame"]
        else:
            out.append({"first": f["frame"], "last": f["frame"], "origin": origin})
    return out


def _track_entry(track: dict[str, Any], cloud: dict[str, Any] | None, image: str | None,
                 time_of: Callable[[int], float], stride: int) -> dict[str, Any]:
    visible = [f["frame"] for f in track["frames"] if not f["outside"]]
    local3d = None
    if cloud is not None:
        local3d = {"ply": cloud["ply"], "viser": cloud["viser"], "point_count": cloud["point_count"],
                   "extent": cloud["extent"], "score": cloud["score"], "feasible": cloud["feasible"],
                   "scale": "relative", "note": SCALE_NOTE}
    first, last = track["first"], track["last"]
    return {
        "track_id": track["id"],
        "prompt": track["prompt"] and {k: track["prompt"][k] for k in PROMPT_KEYS if k in track["prompt"]},
        "first_frame": first, "last_frame": last, "representative_frame": track["representative"],
        "first_time_s": None if first is None else round(time_of(first), 4),
        "last_time_s": None if last is None else round(time_of(last), 4),
        "tracked_frames": len(visible),
        "intervals": _intervals(visible, stride),
        "lost_intervals": _intervals(lost_frames(track["frames"]), stride),
        "keyframes": track.get("keyframes", []),
        "frame_origins": _origins(track, stride),
        "node_context": track.get("nodes") or {},
        "quality": {"flags": track["quality"].get("flags", []), "local3d": track["quality"].get("local3d"),
                    "blur": track["quality"].get("blur"), "washing": track["quality"].get("washing"),
                    "drift": track["quality"].get("drift")},
        "representative_image": image,
        "local3d": local3d,
        "engine": {k: v for k, v in track.get("engine", {}).items() if k in ENGINE_KEYS},
    }


def build_record(*, procedure: dict[str, Any], provenance: dict[str, Any], topology: dict[str, Any] | None,
                 tracks: list[dict[str, Any]], clouds: dict[int, dict[str, Any]], pairs: list[dict[str, Any]],
                 lesions: list[dict[str, Any]], decisions: list[dict[str, Any]], images: dict[int, str],
                 time_of: Callable[[int], float]) -> dict[str, Any]:
    """The record document.

    tracks: Track.to_json(id) dicts (with `nodes`); clouds: track id -> cloud facts with `ply`/`viser`
    references; pairs: PairScore.to_dict(); lesions: Lesion.to_dict(); decisions: {a, b, action, user,
    time, note, stale} in log order (a lesion lists only the ones in force); images: track id ->
    representative image (file name or data URI)."""
    stride = int(procedure["stride"])
    by_id = {t["id"]: t for t in tracks}
    lesion_entries = []
    for lesion in sorted(lesions, key=lambda x: x["lesion_id"]):
        members = set(lesion["tracks"])
        entries = [_track_entry(by_id[t], clouds.get(t), images.get(t), time_of, stride)
                   for t in sorted(members) if t in by_id]
        nodes = sorted({n for e in entries for n in e["node_context"].get("localized_nodes", [])}
                       | {n for e in entries for n in e["node_context"].get("mapping_nodes", [])})
        lesion_entries.append({
            "lesion_id": lesion["lesion_id"],
            "tracks": entries,
            "intervals": sorted(iv for e in entries for iv in e["intervals"]),
            "nodes": nodes,
            "identity": {
                "edges": lesion.get("edges", []),
                "pairs": [{k: p[k] for k in ("a", "b", "score", "components", "proposal", "reason")}
                          for p in pairs if p["a"] in members or p["b"] in members],
            },
            "decisions": [d for d in decisions if (d["a"] in members or d["b"] in members) and not d.get("stale")],
        })
    return {
        "schema": RECORD_SCHEMA,
        "procedure": procedure,
        "provenance": provenance,
        "topology": topology_summary(topology),
        "identity_summary": {k: sum(p["proposal"] == k for p in pairs) for k in ("auto-merge", "review", "reject")},
        "lesions": lesion_entries,
        "decisions": decisions,
        "scale_note": SCALE_NOTE,
    }


def validate_record(record: dict[str, Any]) -> list[str]:
    """Schema problems of a record, as readable lines (empty = valid)."""
    import jsonschema

    schema = json.loads(SCHEMA_PATH.read_text())
    validator = jsonschema.Draft202012Validator(schema)
    return [f"{'/'.join(str(p) for p in e.absolute_path) or '(root)'}: {e.message}"
            for e in sorted(validator.iter_errors(record), key=lambda e: list(e.absolute_path))]
