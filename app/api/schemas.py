"""Response models of the JSON API, in one place, so that /openapi.json describes every answer and the
browser code can rely on it. Row models and their `*Public` views live in app/models; the models here
describe what a route assembles from several rows or from a stage's document.

The models of assembled documents (`Document`) leave out keys they do not name, so that a document a
stage wrote before or after this code (a key added or since removed) still answers instead of failing
with a 500; tests/api/test_typed_answers.py compares the answers with the stored documents and fails on
a key a model leaves out. `Open` ones pass unknown keys through: an engine's own info, and /health."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.core.fields import UTCDatetime
from app.models import (
    DecisionPublic,
    JobPublic,
    ProcedurePublic,
    PromptPublic,
    TopologyPublic,
    TrackPublic,
    UserPublic,
)
from app.pipeline.identity import IdentityParams
from app.pipeline.record import SCHEMA_PATH as RECORD_SCHEMA_PATH
from app.services.cross_exam import SCHEMA_PATH as PATIENT_SCHEMA_PATH

Proposal = Literal["auto-merge", "review", "reject"]


class Document(BaseModel):
    model_config = ConfigDict(extra="ignore")


class Open(BaseModel):
    """For documents whose producer may add keys (an engine's info, the health probe): passed through."""

    model_config = ConfigDict(extra="allow")


class Ok(Document):
    ok: bool


# --- errors -----------------------------------------------------------------------------------------
# One model for every error answer, whatever raised it (a route, a dependency, request validation, the
# body cap): `detail` is a sentence, FastAPI's list of validation issues, or a message with the
# problems of a refused batch (stage params, an import). app/api/responses.py declares it for every
# status code each route answers.

class ValidationIssue(Open):
    """One problem of a request that failed validation (FastAPI's shape; `input` and `ctx` may follow)."""

    loc: list[str | int] = Field(description="where: body, query, path, header or cookie, then the field")
    msg: str
    type: str


class Problems(Open):
    message: str
    problems: list[dict[str, Any] | list[Any]] = Field(description="each refused item, and why")


class ErrorResponse(BaseModel):
    detail: str | list[ValidationIssue] | Problems


# --- auth, admin, uploads ---------------------------------------------------------------------------

class Me(BaseModel):
    user: UserPublic
    csrf_token: str


class ArchivedProcedure(ProcedurePublic):
    deleted_at: UTCDatetime
    deleted_by: int | None


class ArchivedRecord(BaseModel):
    procedure: ArchivedProcedure
    decisions: list[DecisionPublic]


class AuditEventPublic(BaseModel):
    id: int
    at: UTCDatetime
    user_id: int | None
    action: str
    target_type: str
    target_id: int | None
    detail: dict[str, Any] = Field(description="what the action touched; its keys depend on the action")


class UploadResult(BaseModel):
    procedure: ProcedurePublic
    job: JobPublic


class UploadState(BaseModel):
    id: str
    filename: str
    size: int
    offset: int = Field(description="bytes the server holds: where the next chunk starts")


class RegistryPublic(BaseModel):
    stride: int
    count: int
    offset: int
    video_frames: list[int]
    timestamps_s: list[float]


class ImportResult(BaseModel):
    boxes_read: int
    prompts_created: int
    prompts: list[PromptPublic]


# --- health -----------------------------------------------------------------------------------------
# Open, not Document: the liveness probe answers whatever the worker monitor adds rather than fail on it.

class QueueState(Open):
    backend: str
    pending: int | None = Field(description="tasks waiting in the queue; null when it is unreachable")


class JobCounts(Open):
    queued: int
    running: int
    waiting: int = Field(description="fanned-out stages waiting for their part jobs, which hold no worker "
                         "(the parts count as queued or running)")
    stale: int = Field(description="running jobs whose heartbeat is too old")
    newest_heartbeat_age_s: float | None


class WorkerState(Open):
    in_process: bool
    alive: bool
    heartbeat_age_s: float | None


class Health(Open):
    status: Literal["ok", "degraded"]
    version: str
    queue: QueueState
    jobs: JobCounts
    worker: WorkerState
    problems: list[str]


# --- Layer 1 ----------------------------------------------------------------------------------------

class NodeGrowth(Document):
    """Node count after each sampled registry frame (parallel arrays)."""

    registry_index: list[int]
    video_frame: list[int]
    nodes: list[int]


class EntryCut(Document):
    video_frame: int
    registry_index: int
    source: Literal["median", "physician"]


class RevisitSummary(Document):
    localized_fraction: float
    events: int
    distinct_revisit_nodes: int
    max_gap: int
    queries: int


class VariantRow(RevisitSummary):
    """One row of the paper's revisit table."""

    variant: str


class TopologySummary(TopologyPublic):
    variant_table: list[VariantRow]


class Assignments(Document):
    """Every query frame of a variant as parallel arrays; node[i] null = not localized."""

    variant: str
    map: Literal["entry", "full"]
    gate: float
    entry_cut: EntryCut
    summary: RevisitSummary
    video_frame: list[int]
    registry_index: list[int]
    node: list[int | None]
    mass: list[float]


class RevisitPublic(Document):
    video_frame: int
    registry_index: int
    node: int
    gap: int = Field(description="registry frames between the query and its node's span")


class RevisitsPublic(BaseModel):
    variant: str
    count: int
    offset: int
    data: list[RevisitPublic]


# --- Layer 2 ----------------------------------------------------------------------------------------

class TrackFrames(Document):
    """Parallel arrays, one entry per tracked frame."""

    frame: list[int]
    box: list[Annotated[list[float], Field(min_length=4, max_length=4)]] = Field(
        description="x0, y0, x1, y1 in source pixels")
    score: list[float]
    outside: list[bool]
    has_mask: list[bool]


class TrackDetail(TrackPublic):
    frames: TrackFrames


# --- Layer 4 ----------------------------------------------------------------------------------------

class PhysicianEdge(Document):
    """A join a physician confirmed."""

    a: int
    b: int
    source: Literal["physician"]
    user: str
    time: UTCDatetime = Field(description="when the physician decided")


class AutoMergeEdge(Document):
    """A join the scores proposed (auto-merge), not yet decided by a physician."""

    a: int
    b: int
    source: Literal["auto-merge"]
    score: float


Edge = Annotated[PhysicianEdge | AutoMergeEdge, Field(discriminator="source")]


class BlockedPhysicianEdge(PhysicianEdge):
    reason: str = Field(description="the constraint that refused the join")


class BlockedAutoMergeEdge(AutoMergeEdge):
    reason: str = Field(description="the constraint that refused the join")


BlockedEdge = Annotated[BlockedPhysicianEdge | BlockedAutoMergeEdge, Field(discriminator="source")]


class LesionPublic(Document):
    lesion_id: int = Field(description="the smallest track id of the lesion")
    tracks: list[int]
    n_tracks: int
    edges: list[Edge] = Field(description="the joins that built it")


class IdentityCounts(Document):
    model_config = ConfigDict(populate_by_name=True)

    auto_merge: int = Field(alias="auto-merge")
    review: int
    reject: int
    pairs: int
    queued: int
    decided: int
    lesions: int


class EngineInfo(Open):
    """An engine's `info()`: name and version, and whatever parameters that engine records."""
    name: str
    version: str


class IdentitySummary(Document):
    scored: bool = Field(description="whether the identity stage has run")
    params: IdentityParams
    engine: EngineInfo | None = Field(description="the embedder that scored the pairs")
    counts: IdentityCounts
    lesions: list[LesionPublic]
    blocked: list[BlockedEdge]


class DecisionResult(IdentitySummary):
    decision: DecisionPublic


class EvidenceView(Document):
    """One side of a pair: the frame the appearance term compared, as image URLs."""

    track: int
    frame: int
    outline: str
    mask: str


class Evidence(Document):
    a: EvidenceView | None
    b: EvidenceView | None


class PairFields(Document):
    a: int
    b: int
    score: float
    components: dict[str, float | None] = Field(description="appearance / node / temporal (null = no "
                                                "evidence) and the raw terms behind them")
    proposal: Proposal
    reason: str
    cannot_link_frame: int | None
    gap_registry: int
    gap_frames: int
    gap_seconds: float | None
    shared_nodes: list[int]
    views: list[int] | None = Field(description="video frames of the best-matching views (a's, b's)")
    a_key: str | None = Field(description="send back with a decision (DecisionCreate.a_key)")
    b_key: str | None
    lesion_a: int | None
    lesion_b: int | None
    evidence: Evidence


class PairPublic(PairFields):
    pass


class QueueItemPublic(PairFields):
    uncertainty: float = Field(description="distance of the score to the nearer threshold")
    already_same_lesion: bool


class QueuePublic(Document):
    count: int
    data: list[QueueItemPublic]
    changed: list[DecisionPublic] = Field(default_factory=list, description="decided pairs whose track a "
                                          "physician corrected since: track changed since decided, still in force")


# --- reports ----------------------------------------------------------------------------------------

class RevisitVariantRow(Document):
    method: str | None
    localized_fraction: float | None
    events: int | None
    distinct_revisit_nodes: int | None
    max_gap: int | None


class LocalizationRow(Document):
    variant: str | None
    precision: float | None
    recall: float | None
    returning_precision: float | None
    returning_recall: float | None
    repass_recall: float | None
    tolerance: float | None


class IdentityGridRow(Document):
    threshold: float | None
    merged: int | None
    queue: int | None
    rejected: int | None
    gt_mixed_clusters: int | None
    purity: float | None
    recall: float | None


class DepthRow(Document):
    method: str
    absrel: float | None
    rmse_mm: float | None
    delta125: float | None


class Reports(Document):
    """The evaluation's sections as flat tables; a section is absent when the evaluation has none,
    and the whole answer is {} when the procedure was not evaluated."""

    revisit_variants: list[RevisitVariantRow] | None = None
    localization_vs_ground_truth: list[LocalizationRow] | None = None
    tracking_vs_ground_truth: dict[str, float | str | bool | None] | None = None
    identity_threshold_grid: list[IdentityGridRow] | None = None
    depth_metrics: list[DepthRow] | None = None
    quality_flag_counts: dict[str, int] | None = None
    figures: dict[str, str] | None = Field(default=None, description="figure name -> PNG URL")


def binary(media_type: str, description: str) -> dict[str, Any]:
    """`responses=` for a route that answers a file, so OpenAPI names its media type instead of JSON."""
    return {200: {"description": description, "content": {media_type: {"schema": {"type": "string",
                                                                                  "format": "binary"}}}}}


# --- the lesion record --------------------------------------------------------------------------------

def _inline(node: Any, defs: dict[str, Any]) -> Any:
    if isinstance(node, dict):
        ref = node.get("$ref", "")
        if ref.startswith("#/$defs/"):
            return _inline(defs[ref.removeprefix("#/$defs/")], defs)
        return {k: _inline(v, defs) for k, v in node.items()}
    if isinstance(node, list):
        return [_inline(v, defs) for v in node]
    return node


@cache
def record_schema() -> dict[str, Any]:
    """app/schemas/record.schema.json (the record's one description) as an OpenAPI response schema: its
    `$defs` inlined, since inside /openapi.json a `#/$defs/...` reference would point at the wrong root,
    and without `$id` / `$schema`, which would re-base the document's other references."""
    return document_schema(RECORD_SCHEMA_PATH)


@cache
def patient_record_schema() -> dict[str, Any]:
    """app/schemas/patient.schema.json as an OpenAPI response schema (as record_schema)."""
    return document_schema(PATIENT_SCHEMA_PATH)


def document_schema(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text())
    defs = doc.pop("$defs", {})
    doc.pop("$id", None)
    doc.pop("$schema", None)
    return _inline(doc, defs)
