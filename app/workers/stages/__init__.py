"""Stage registry. A stage is `run(ctx)`; `then(ctx)` names the stages to enqueue after success;
`params` is the model of the params it accepts (what its run code reads, with their valid ranges).

A stage whose work splits per track fans out instead: `parts(ctx)` gives the params of one part job
per track (of stage `part`, registered with `register_part`, which no API caller can enqueue), any
worker takes them, and the stage's job waits; when every part is done the stage's job runs again and
`join(ctx, parts)` finishes it (one write transaction), before `then`.

Each stage module wraps a pure function from app/pipeline: load inputs, call it, write outputs in one
transaction (replacing earlier outputs, so a re-run is idempotent)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from app.core.fields import INT64_MAX
from app.workers.context import StageContext

# Row ids a stage may be given: every prompt or track of one procedure fits many times over.
MAX_IDS = 100_000
RowId = Annotated[int, Field(ge=1, le=INT64_MAX)]
VideoFrame = Annotated[int, Field(ge=0, le=INT64_MAX, description="a video frame index")]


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
    """A finished part job, as the join sees it."""

    job_id: int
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


STAGES: dict[str, Stage] = {}
# Part stages: run only as the parts of a fanned-out stage's job, never enqueued on their own.
PART_STAGES: dict[str, Stage] = {}


def register(stage: Stage) -> Stage:
    if stage.parts is not None and (stage.part not in PART_STAGES or stage.join is None):
        raise ValueError(f"stage {stage.name}: a fan-out needs a registered part stage and a join")
    STAGES[stage.name] = stage
    return stage


def register_part(stage: Stage) -> Stage:
    PART_STAGES[stage.name] = stage
    return stage


def stage_of(name: str) -> Stage:
    return STAGES[name] if name in STAGES else PART_STAGES[name]


def _load_all() -> None:
    from app.workers.stages import identity, ingest, local3d, topology, tracking  # noqa: F401


_load_all()
