"""Linking a later procedure (this job's) to an earlier one of the same patient: B's frames on A's
map, then the lesion pairs across the two (app/pipeline/cross_exam.py). Reads both procedures' stored
Layer 1 output, tracks and lesions through their stores; decodes only the frames of the tracks' views."""

from __future__ import annotations

from app.engines.base import verifier_of
from app.engines.descriptor.shared import same_engine, shared_columns
from app.engines.load import load_engine
from app.pipeline.cross_exam import link
from app.pipeline.identity import IdentityParams, TrackInput
from app.pipeline.topology.result import load_descriptors
from app.stages.base import RowId, Stage, StageContext, StageParams
from app.stages.identity import store_inputs
from app.stores.base import RunStore


class CrossExamParams(StageParams):
    earlier: RowId


def _side(store: RunStore, which: str) -> tuple[dict, object, list[TrackInput], dict[int, list[int]]]:
    doc = store.topology()
    if doc is None:
        raise ValueError(f"the {which} procedure has no Layer 1 map yet: run its topology first")
    tracks = store.tracks()
    lesions = {les["lesion_id"]: list(les["tracks"]) for les in (store.documents()["identity"] or {}).get("lesions", [])}
    inputs = store_inputs(store, tracks, store.facts().stride) if tracks else []
    # a track Layer 4 never saw (no pairs: a lone track) is a lesion of its own
    for t in tracks:
        if not any(t.id in members for members in lesions.values()):
            lesions[t.id] = [t.id]
    return doc, load_descriptors(store.descriptors_path()), inputs, lesions


def run(ctx: StageContext) -> None:
    params = CrossExamParams.model_validate(ctx.params)
    ctx.progress(0.0, "reading both procedures")
    doc_a, desc_a, tracks_a, lesions_a = _side(ctx.store_of(params.earlier), "earlier")
    doc_b, desc_b, tracks_b, lesions_b = _side(ctx.store, "later")
    if not same_engine(doc_a["descriptor"], doc_b["descriptor"]):
        raise ValueError("the two procedures' Layer 1 descriptors come from different engines or parameters: "
                         "run Layer 1 again on the earlier one")
    columns = shared_columns(doc_a["descriptor"], desc_a.shape[1])
    if columns is None:
        raise ValueError(f"the {doc_a['descriptor'].get('name')} descriptor has no columns two procedures share")
    embedder = load_engine("embedder", ctx.settings)
    ctx.set_engine(embedder.name, str(embedder.version))
    ctx.check_cancel()
    result = link(doc_a, desc_a, doc_b, desc_b, columns, tracks_a, lesions_a, tracks_b, lesions_b, embedder,
                  IdentityParams.from_settings(ctx.settings), verifier_of(embedder),
                  progress=lambda f, m: ctx.progress(0.2 + 0.8 * f, m))
    ctx.check_cancel()
    ctx.store.save_cross_link(params.earlier, result.to_dict(), ctx.job_id)
    counts = {k: sum(p.proposal == k for p in result.pairs) for k in ("auto-merge", "review", "reject")}
    ctx.progress(1.0, f"linked: {result.localization.to_dict()['localized_fraction']:.0%} of frames placed; "
                      + ", ".join(f"{v} {k}" for k, v in counts.items()))


STAGE = Stage("cross_exam", run, params=CrossExamParams, waits_for=("ingest", "topology", "localize", "tracking",
                                                                     "identity"))
