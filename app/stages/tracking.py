"""Layer 2 stage: track prompts (the given ones, or every prompt without a track). A prompt's earlier
track is replaced, with what was derived from it. Node context is the store's to attach, from the
topology it holds when it saves the tracks (and again whenever Layer 1 is saved): a part that reads
Layer 1 itself may run before Layer 1 finishes, and its join after.
It fans out: one `tracking.prompt` part per prompt; each keeps its track in the store, and the join
saves them all at once (in prompt frame order, so track ids follow the prompts however the parts
were shared out)."""

from __future__ import annotations

from pydantic import Field

from app.engines.load import load_engine
from app.pipeline.tracking import track_prompt
from app.stages.base import MAX_IDS, Followups, Part, RowId, Stage, StageContext, StageParams


class TrackingParams(StageParams):
    # These prompts of the procedure (tracked again if they were); none: every prompt without a track.
    prompt_ids: list[RowId] | None = Field(default=None, max_length=MAX_IDS)


class PromptPartParams(StageParams):
    prompt_id: RowId


def parts(ctx: StageContext) -> list[dict]:
    """One part per prompt, in frame order."""
    prompts = ctx.store.prompts(TrackingParams.model_validate(ctx.params).prompt_ids)
    if not prompts:
        ctx.progress(1.0, "no prompts to track")
    return [{"prompt_id": p.id} for p in prompts]


def run_prompt(ctx: StageContext) -> None:
    """One prompt's track, computed and kept for the join; no track is saved here."""
    prompt_id = PromptPartParams.model_validate(ctx.params).prompt_id
    stored = next(iter(ctx.store.prompts([prompt_id])), None)
    if stored is None:
        raise ValueError(f"prompt {prompt_id} is gone")
    prompt = stored.prompt
    tracker = load_engine("tracker", ctx.settings)
    ctx.set_engine(tracker.name, str(tracker.version))

    def report(done: int, bound: int) -> None:
        ctx.progress(done / max(bound, 1), f"prompt at frame {prompt.frame}: {done} frames")

    track = track_prompt(ctx.store.video_path(), prompt, tracker, stride=ctx.store.facts().stride, progress=report,
                         cancelled=ctx.cancelled)
    ctx.check_cancel()
    ctx.store.keep_track(ctx.job_id, prompt_id, track)
    ctx.progress(1.0, f"prompt at frame {prompt.frame}: {len(track.tracked)} frames tracked")


def join(ctx: StageContext, done: list[Part]) -> None:
    """Every part's track at once, replacing the prompts' earlier tracks. A prompt deleted while it
    was tracked is skipped."""
    ctx.check_cancel()
    engine = next((part for part in done if part.engine_name), None)  # a part with nothing to do names none
    if engine is not None:
        ctx.set_engine(engine.engine_name, engine.engine_version or "")
    saved = ctx.store.save_tracks([part.job_id for part in done], ctx.job_id)
    ctx.progress(1.0, f"{saved} track(s)")


def then(ctx: StageContext) -> Followups:
    ids = ctx.store.track_ids_of_job(ctx.job_id)
    ctx.store.drop_kept(ctx.part_keys())  # the tracks are saved now
    return [("local3d", {"track_ids": ids}), ("identity", {}), ("proposals", {"track_ids": ids})] if ids else []


PART = Stage("tracking.prompt", run_prompt, params=PromptPartParams)
# Its parts track at ingest's stride: before ingest saves it, a procedure's stride is a placeholder.
STAGE = Stage("tracking", then=then, params=TrackingParams, parts=parts, part=PART.name, join=join,
              waits_for=("ingest",))
