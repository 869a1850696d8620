"""Layer 2 corrections as a stage: the physician's keyframes, ends, splits and joins, applied to the
procedure's tracks in the order they were asked for. A job takes the queued corrections one at a time
(a correction asked for while one runs waits for it: the store hands out one at a time per procedure)
and then has Layer 3 re-run for the tracks it changed and Layer 4 for the procedure. A correction that
no longer fits the track when its turn comes (an earlier one ended the track before its frame) fails
with the reason, and the queue goes on."""

from __future__ import annotations

from dataclasses import replace
from datetime import UTC, datetime
from typing import Any, cast

from app.engines.load import load_engine
from app.pipeline.tracking.correct import (
    CorrectionRefused,
    Keyframe,
    check_frame,
    check_split,
    end_track,
    join_frames,
    repropagate,
    split_track,
)
from app.pipeline.tracking.prompts import make_prompt
from app.pipeline.video import VideoFrames
from app.stages.base import Followups, Stage, StageContext
from app.stores.corrections import (
    CorrectionOutcome,
    CorrectionStore,
    CorrectionTask,
    EditableTrack,
    StoredKeyframe,
)


def _store(ctx: StageContext) -> CorrectionStore:
    return cast(CorrectionStore, ctx.store)


def pipeline_keyframes(et: EditableTrack) -> list[Keyframe]:
    """The track's keyframes as re-propagation anchors: the physician's, and its prompt where the track
    still spans it (a keyframe on the prompt's frame replaces the prompt's box)."""
    keys = {k.frame: Keyframe(k.frame, k.box, "keyframe") for k in et.keyframes}
    frames = et.track.frames
    prompt = et.track.prompt
    if et.prompt_id is not None and frames and frames[0].frame <= prompt.frame <= frames[-1].frame:
        keys.setdefault(prompt.frame, Keyframe(prompt.frame, prompt.box, "prompt"))
    return [keys[f] for f in sorted(keys)]


def _rows(et: EditableTrack) -> list[tuple[int, bool]]:
    return [(f.frame, f.outside) for f in et.track.frames]


class Corrector:
    """Applies one correction to the tracks it names, with the tracker and the video read lazily."""

    def __init__(self, ctx: StageContext):
        self.ctx, self.store = ctx, _store(ctx)
        self._tracker: Any = None

    def tracker(self) -> Any:
        if self._tracker is None:
            self._tracker = load_engine("tracker", self.ctx.settings)
            self.ctx.set_engine(self._tracker.name, str(self._tracker.version))
        return self._tracker

    def track(self, track_id: int) -> EditableTrack:
        et = self.store.editable_track(track_id)
        if et is None:
            raise CorrectionRefused(f"track {track_id} is not a track of this procedure (gone, joined into another "
                                    "or tracked again)")
        return et

    def repropagated(self, et: EditableTrack, changed: list[int], label: str) -> EditableTrack:
        tracker = self.tracker()

        def report(done: int, bound: int) -> None:
            self.ctx.progress(min(done / bound, 0.99), f"{label}: {done} frames re-propagated")

        with VideoFrames(self.ctx.store.video_path(), getattr(tracker, "work_width", None)) as source:
            track = repropagate(source, tracker, et.track, pipeline_keyframes(et), changed,
                                progress=report, cancelled=self.ctx.cancelled)
        return replace(et, track=track)

    def apply(self, task: CorrectionTask) -> CorrectionOutcome:
        et = self.track(task.track_id)
        label = f"correction {task.id} ({task.action}) of track {task.track_id}"
        count, stride = self.store.video_frame_count(), et.track.stride
        if task.action in ("keyframe", "accept"):
            check_frame(task.track_id, _rows(et), stride, task.frame, count, tracked=task.action == "accept")
            if task.action == "keyframe":
                w, h = et.track.source_size
                try:
                    make_prompt(task.frame, list(task.box), width=w, height=h, frame_count=count)
                except ValueError as exc:
                    raise CorrectionRefused(str(exc)) from exc
            box = task.box if task.action == "keyframe" else \
                next(f.box for f in et.track.frames if f.frame == task.frame)
            key = StoredKeyframe(task.frame, tuple(box), "drawn" if task.action == "keyframe" else "accepted",
                                 task.user_id, datetime.now(UTC))
            et.keyframes = sorted([k for k in et.keyframes if k.frame != task.frame] + [key], key=lambda k: k.frame)
            return CorrectionOutcome([self.repropagated(et, [task.frame], label)])
        if task.action == "delete_keyframe":
            if all(k.frame != task.frame for k in et.keyframes):
                raise CorrectionRefused(f"frame {task.frame} is not a keyframe of track {task.track_id}")
            et.keyframes = [k for k in et.keyframes if k.frame != task.frame]
            return CorrectionOutcome([self.repropagated(et, [task.frame], label)])
        if task.action == "end":
            check_frame(task.track_id, _rows(et), stride, task.frame, count, tracked=True)
            forward = task.params["direction"] == "forward"
            et.track = end_track(et.track, task.frame, task.params["direction"])
            et.keyframes = [k for k in et.keyframes if (k.frame <= task.frame if forward else k.frame >= task.frame)]
            return CorrectionOutcome([et])
        if task.action == "split":
            return self.split(et, task, count)
        if task.action == "join":
            return self.join(et, task, label)
        raise CorrectionRefused(f"unknown correction {task.action!r}")

    def split(self, et: EditableTrack, task: CorrectionTask, count: int) -> CorrectionOutcome:
        check_frame(task.track_id, _rows(et), et.track.stride, task.frame, count, tracked=True)
        check_split(task.track_id, _rows(et), task.frame)
        before, after = split_track(et.track, task.frame)
        parts = [EditableTrack(None, None, before, [k for k in et.keyframes if k.frame < task.frame]),
                 EditableTrack(None, None, after, [k for k in et.keyframes if k.frame >= task.frame])]
        # The part that holds the prompt keeps the track's id (and the decisions made on it).
        kept = 1 if et.prompt_id is not None and et.track.prompt.frame >= task.frame else 0
        parts[kept].id, parts[kept].prompt_id = et.id, et.prompt_id
        for part in parts:
            if not pipeline_keyframes(part):  # anchor it where it was cut, for corrections to come
                at = part.track.first if part is parts[1] else part.track.last
                box = next(f.box for f in part.track.frames if f.frame == at)
                part.keyframes = [StoredKeyframe(at, tuple(box), "split", task.user_id, datetime.now(UTC))]
        return CorrectionOutcome(parts)

    def join(self, et: EditableTrack, task: CorrectionTask, label: str) -> CorrectionOutcome:
        other_id = int(task.params["other"])
        if other_id == et.id:
            raise CorrectionRefused("a track cannot be joined with itself")
        other = self.track(other_id)
        a, b = sorted([et, other], key=lambda t: (t.track.first if t.track.first is not None else -1))
        try:
            frames = join_frames(a.track, b.track)
        except ValueError as exc:
            raise CorrectionRefused(str(exc)) from exc
        keys = list(a.keyframes) + list(b.keyframes)
        if b.prompt_id is not None and b.track.first is not None and \
                b.track.first <= b.track.prompt.frame <= (b.track.last or -1):
            keys.append(StoredKeyframe(b.track.prompt.frame, b.track.prompt.box, "joined", task.user_id,
                                       datetime.now(UTC)))
        merged = EditableTrack(a.id, a.prompt_id, replace(a.track, frames=frames, last=b.track.last, ended={
            "backward": a.track.ended.get("backward"), "forward": b.track.ended.get("forward")}),
            sorted({k.frame: k for k in keys}.values(), key=lambda k: k.frame))
        b_keys = [k.frame for k in pipeline_keyframes(merged) if k.frame >= (b.track.first or 0)]
        changed = b_keys[:1] or [b.track.first]
        return CorrectionOutcome([self.repropagated(merged, changed, label)], removed=[b.id])


def run(ctx: StageContext) -> None:
    store = _store(ctx)
    corrector = Corrector(ctx)
    applied = 0
    while (task := store.claim_correction(ctx.job_id)) is not None:
        ctx.progress(0.0, f"correction {task.id}: {task.action} of track {task.track_id}")
        try:
            if task.action == "undo":
                store.undo_correction(task)
            else:
                store.apply_correction(task, corrector.apply(task))
            applied += 1
        except CorrectionRefused as exc:
            store.fail_correction(task, str(exc))
    ctx.progress(1.0, f"{applied} correction(s) applied")


def on_failure(ctx: StageContext, message: str) -> None:
    _store(ctx).fail_running_corrections(ctx.job_id, message)


def then(ctx: StageContext) -> Followups:
    ids = _store(ctx).corrected_track_ids(ctx.job_id)
    return [("local3d", {"track_ids": ids}), ("identity", {})] if ids else []


STAGE = Stage("tracking.correct", run, then=then, on_failure=on_failure, waits_for=("ingest", "tracking"))
