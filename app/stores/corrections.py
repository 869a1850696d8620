"""What the correction stage reads and writes, whichever store holds the procedure: the next correction
in the queue, a track as it can be edited (its frames, prompt and keyframes) and the outcome."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Protocol

from app.pipeline.tracking import Track
from app.values import Box


@dataclass(frozen=True)
class StoredKeyframe:
    frame: int
    box: Box
    kind: str  # drawn | accepted | split | joined
    user_id: int | None = None
    at: datetime | None = None


@dataclass
class EditableTrack:
    """A track with what a correction may change. id None: a track the correction makes (a split's part)."""

    id: int | None
    prompt_id: int | None
    track: Track
    keyframes: list[StoredKeyframe] = field(default_factory=list)


@dataclass(frozen=True)
class CorrectionTask:
    id: int
    action: str  # keyframe | accept | delete_keyframe | end | split | join | undo
    track_id: int
    frame: int | None
    box: Box | None
    params: dict[str, Any]
    user_id: int | None


@dataclass
class CorrectionOutcome:
    tracks: list[EditableTrack]  # written back (one kept id each, or new)
    removed: list[int] = field(default_factory=list)  # tracks it takes away (a join's later track)
    message: str = ""


class CorrectionStore(Protocol):
    def claim_correction(self, job_id: int) -> CorrectionTask | None:
        """The next correction to apply, in the order they were asked for; None when there is none or
        another job is applying one of this procedure's (that job takes the rest after it)."""

    def editable_track(self, track_id: int) -> EditableTrack | None: ...

    def video_frame_count(self) -> int: ...

    def apply_correction(self, task: CorrectionTask, outcome: CorrectionOutcome) -> list[int]:
        """Writes the outcome (keeping what it replaces for an undo), marks the task done; the ids of
        the tracks it left."""

    def undo_correction(self, task: CorrectionTask) -> list[int]:
        """Puts back what the track's latest correction replaced; CorrectionRefused where it cannot."""

    def fail_correction(self, task: CorrectionTask, message: str) -> None: ...

    def fail_running_corrections(self, job_id: int, message: str) -> None: ...

    def corrected_track_ids(self, job_id: int) -> list[int]: ...
