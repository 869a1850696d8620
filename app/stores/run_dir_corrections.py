"""Corrections in a run directory (RunDirStore's part for the `tracking.correct` stage): `analyze
--keyframes FILE` queues the file's keyframes and the same stage applies them, in file order. A
corrected track keeps its id; its frames say where each box came from (`origin`) and the track lists
its keyframes, as the server's record does. Undo is the server's (a headless run has nothing to undo)."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app.pipeline.linking import frame_nodes_of, node_context
from app.pipeline.tracking import Track, TrackFrame
from app.pipeline.tracking.correct import CorrectionRefused
from app.pipeline.tracking.prompts import Prompt
from app.stores.corrections import CorrectionOutcome, CorrectionTask, EditableTrack, StoredKeyframe

MAX_KEYFRAME_FILE_BYTES = 1 << 20


def load_keyframe_file(path: Path) -> list[dict[str, Any]]:
    """`[{"track": id, "frame": int, "box": [x0, y0, x1, y1]}]` (track ids as the run assigns them: 1, 2, …
    in prompt frame order); ValueError naming the first bad item."""
    if path.stat().st_size > MAX_KEYFRAME_FILE_BYTES:
        raise ValueError(f"{path} is over {MAX_KEYFRAME_FILE_BYTES} bytes")
    items = json.loads(path.read_text())
    if not isinstance(items, list):
        raise ValueError(f"{path}: a list of keyframes is expected")
    for i, item in enumerate(items):
        ok = isinstance(item, dict) and set(item) == {"track", "frame", "box"} and \
            all(isinstance(item[k], int) and not isinstance(item[k], bool) for k in ("track", "frame")) and \
            isinstance(item["box"], list) and len(item["box"]) == 4 and \
            all(isinstance(v, int | float) and not isinstance(v, bool) for v in item["box"])
        if not ok:
            raise ValueError(f"{path}: item {i} is not {{\"track\": int, \"frame\": int, \"box\": [4 numbers]}}")
    return items


class RunDirCorrections:
    """Mixed into RunDirStore (its _tracks, _masks, _write_tracks and topology)."""

    def queue_keyframes(self, items: list[dict[str, Any]]) -> None:
        self._queued: list[CorrectionTask] = [
            CorrectionTask(i, "keyframe", it["track"], it["frame"], tuple(float(v) for v in it["box"]), {}, None)
            for i, it in enumerate(items, start=1)]
        self._corrected: set[int] = set()

    def claim_correction(self, job_id: int) -> CorrectionTask | None:
        queued = getattr(self, "_queued", [])
        return queued.pop(0) if queued else None

    def video_frame_count(self) -> int:
        return self.facts().frame_count

    def editable_track(self, track_id: int) -> EditableTrack | None:
        doc = next((t for t in self._tracks if t["id"] == track_id), None)
        if doc is None:
            return None
        masks = self._masks[track_id]["frames"]
        frames = [TrackFrame(f["frame"], tuple(f["box"]), f["score"], f["outside"], masks.get(str(f["frame"])),
                             f.get("origin", "propagated")) for f in doc["frames"]]
        track = Track(prompt=Prompt.from_json(doc["prompt"]), frames=frames, first=doc["first"],
                      representative=doc["representative"], last=doc["last"], quality=doc["quality"],
                      engine=doc["engine"], stride=doc["stride"], source_size=tuple(doc["source_size"]),
                      work_size=tuple(doc["work_size"]), ended=doc["ended"], nodes=doc.get("nodes"))
        keys = [StoredKeyframe(k["frame"], tuple(k["box"]), k["kind"], None, None) for k in doc.get("keyframes", [])]
        return EditableTrack(track_id, self._prompt_of.get(track_id), track, keys)

    def apply_correction(self, task: CorrectionTask, outcome: CorrectionOutcome) -> list[int]:
        if outcome.removed or any(et.id is None for et in outcome.tracks):
            raise CorrectionRefused("a headless run applies keyframes only")
        frame_nodes = frame_nodes_of(self.topology())
        for et in outcome.tracks:
            doc = et.track.to_json(et.id)
            for f, tf in zip(doc["frames"], et.track.frames, strict=True):
                f["origin"] = tf.origin
            doc["keyframes"] = [{"frame": k.frame, "box": [round(float(v), 2) for v in k.box], "kind": k.kind,
                                 "author": None, "time": (k.at or datetime.now(UTC)).isoformat()}
                                for k in et.keyframes]
            doc["nodes"] = node_context(frame_nodes, [f.frame for f in et.track.frames if not f.outside])
            self._tracks = [doc if t["id"] == et.id else t for t in self._tracks]
            self._masks[et.id] = et.track.masks_json()
            (self.out / "masks" / f"track_{et.id}.json").write_text(json.dumps(self._masks[et.id], indent=1))
            self._corrected.add(et.id)
        self._write_tracks()
        return [et.id for et in outcome.tracks]

    def undo_correction(self, task: CorrectionTask) -> list[int]:
        raise CorrectionRefused("a headless run has no correction to undo")

    def fail_correction(self, task: CorrectionTask, message: str) -> None:
        raise CorrectionRefused(f"keyframe {task.id} (track {task.track_id}, frame {task.frame}): {message}")

    def fail_running_corrections(self, job_id: int, message: str) -> None:
        return None

    def corrected_track_ids(self, job_id: int) -> list[int]:
        return sorted(getattr(self, "_corrected", set()))
