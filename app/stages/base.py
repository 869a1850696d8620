"""What a stage is and what it gets. A stage is `run(ctx)`; `then(ctx)` names the stages the queue
runs after it; `params` is the model of the params it accepts (what its run code reads, with their
valid ranges).

A stage whose work splits per track fans out instead: `parts(ctx)` gives the params of one part per
track (a stage of the `part` name, which no API caller can enqueue), and once every part has run,
`join(ctx, parts)` finishes it. The worker runs each part as a job of its own that any worker takes;
`lesionmap analyze` runs them one after another in its process.

Each stage wraps a pure function from app/pipeline: inputs from `ctx.store`, the function, outputs
to `ctx.store` (which replaces what the stage wrote before, so a re-run is idempotent)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Protocol

from pydantic import BaseModel, ConfigDict, Field

from app.core.config import Settings
from app.core.fields import INT64_MAX, JsonInt
from app.stores.base import RunStore


class StageContext(Protocol):
    """What a stage may use: its params, the settings, the procedure's store, and reporting. A job's
    context (app/workers/context.py) and `analyze`'s (app/stages/in_process.py) keep it."""

    job_id: int
    parent_id: int | None  # a part's: the stage run it is a part of
    params: dict[str, Any]
    settings: Settings

    @property
    def store(self) -> RunStore: ...

    def store_of(self, procedure_id: int) -> RunStore:
        """Another procedure's store (linking a later procedure to an earlier one of its patient)."""
        ...

    def progress(self, fraction: float, message: str = "") -> None:
        """Record progress; raises when the run was cancelled."""

    def cancelled(self) -> bool: ...

    def check_cancel(self) -> None: ...

    def set_engine(self, name: str, version: str) -> None: ...

    def part_keys(self) -> list[int]:
        """The keys (`Part.job_id`) of the parts this fanned-out run joined."""


# Row ids a stage may be given: every prompt or track of one procedure fits many times over.
MAX_IDS = 100_000
RowId = Annotated[JsonInt, Field(ge=1, le=INT64_MAX)]
VideoFrame = Annotated[JsonInt, Field(ge=0, le=INT64_MAX, description="a video frame index")]


class StageParams(BaseModel):
    """No params. Subclasses declare theirs; a key a stage does not read is refused, not ignored."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    def problems(self, frame_count: int | None) -> list[str]:
        """What is wrong with these params for a procedure of `frame_count` frames (checks a field
        cannot make alone)."""
        return []


def frame_problems(name: str, frame: int | None, frame_count: int | None) -> list[str]:
    if frame is None or not frame_count or frame < frame_count:
        return []
    return [f"{name}={frame} is beyond the video's last frame {frame_count - 1}"]

Followups = list[tuple[str, dict[str, Any]]]


@dataclass(frozen=True)
class Part:
    """A finished part, as the join sees it."""

    job_id: int  # the part's key: its job's id (in `analyze`, its place in the run)
    params: dict[str, Any]
    engine_name: str | None
    engine_version: str | None


@dataclass(frozen=True)
class Stage:
    name: str
    run: Callable[[StageContext], None] | None = None
    then: Callable[[StageContext], Followups] | None = None
    on_failure: Callable[[StageContext, str], None] | None = None
    params: type[StageParams] = StageParams
    parts: Callable[[StageContext], list[dict[str, Any]]] | None = None
    part: str | None = None
    join: Callable[[StageContext, list[Part]], None] | None = None
    # Reads the whole video and holds something of every frame (Layer 1: ~0.9 GB at 45,000 frames):
    # a worker process runs one such job at a time beside its others, so that its peak stays that of one.
    whole_video: bool = False
    # Stages whose results this one reads: while one of them is being built for the procedure, a job of
    # this stage stays queued (the result it would give is replaced as soon as they finish).
    waits_for: tuple[str, ...] = ()
