"""The stage table: every stage the worker runs through the queue and `lesionmap analyze` runs in its
process, in pipeline order, written once against the RunStore contract (app/stores)."""

from __future__ import annotations

from app.stages import correction, cross_exam, identity, ingest, local3d, proposals, topology, tracking
from app.stages.base import Part, Stage, StageContext, StageParams

# The order `analyze` runs them in; the queue follows each stage's `then`.
PIPELINE: list[Stage] = [ingest.STAGE, topology.STAGE, tracking.STAGE, local3d.STAGE, identity.STAGE]

STAGES: dict[str, Stage] = {stage.name: stage for stage in [*PIPELINE, topology.LOCALIZE, proposals.STAGE,
                                                              correction.STAGE, cross_exam.STAGE]}
# Run by `analyze --propose` after the pipeline, and by the queue after each tracking run.
PROPOSALS = proposals.STAGE
# Run only as the parts of a fanned-out stage, never enqueued on their own.
PART_STAGES: dict[str, Stage] = {stage.name: stage for stage in (tracking.PART, local3d.PART)}


def stage_of(name: str) -> Stage:
    return STAGES[name] if name in STAGES else PART_STAGES[name]


__all__ = ["PART_STAGES", "PIPELINE", "PROPOSALS", "STAGES", "Part", "Stage", "StageContext", "StageParams", "stage_of"]
