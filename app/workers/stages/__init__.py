"""Stage registry. A stage is `run(ctx)`; `then(ctx)` names the stages to enqueue after success.

Each stage module wraps a pure function from app/pipeline: load inputs, call it, write outputs in one
transaction (replacing earlier outputs, so a re-run is idempotent)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.workers.context import StageContext

Followups = list[tuple[str, dict[str, Any]]]


@dataclass(frozen=True)
class Stage:
    name: str
    run: Callable[[StageContext], None]
    then: Callable[[StageContext], Followups] | None = None
    on_failure: Callable[[StageContext, str], None] | None = None


STAGES: dict[str, Stage] = {}


def register(stage: Stage) -> Stage:
    STAGES[stage.name] = stage
    return stage


def _load_all() -> None:
    from app.workers.stages import identity, ingest, local3d, topology, tracking  # noqa: F401


_load_all()
