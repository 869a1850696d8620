"""`analyze`'s runner: a fanned-out stage's parts run one after another, then its join, as the queue
runs them; progress stays within the stage and only grows."""

from __future__ import annotations

import itertools

from app.core.config import Settings
from app.stages import PART_STAGES
from app.stages.base import Stage
from app.stages.in_process import run_stage


def test_parts_then_join_with_their_keys_engine_and_a_growing_progress(tmp_path, monkeypatch):
    log, reports = [], []

    def parts(ctx):
        return [{"item": item} for item in "abc"]

    def run_part(ctx):
        ctx.set_engine("fake", "2")
        ctx.progress(0.5, "half")
        log.append(("part", ctx.params["item"], ctx.parent_id))

    def join(ctx, done):
        ctx.set_engine(done[0].engine_name, done[0].engine_version)
        log.append(("join", [p.params["item"] for p in done], ctx.part_keys()))

    monkeypatch.setitem(PART_STAGES, "fan.part", Stage("fan.part", run_part))
    stage = Stage("fan", parts=parts, part="fan.part", join=join)
    engine = run_stage(stage, store=None, settings=Settings(), report=lambda s, f, m: reports.append((s, f)),
                       ids=itertools.count(1))
    assert engine == ("fake", "2")
    assert log == [("part", "a", 1), ("part", "b", 1), ("part", "c", 1), ("join", ["a", "b", "c"], [2, 3, 4])]
    fractions = [f for _, f in reports]
    assert {s for s, _ in reports} == {"fan"} and fractions == sorted(fractions) and 0 < fractions[0] < fractions[-1] < 1


def test_a_stage_with_no_parts_does_not_join(monkeypatch):
    joined = []
    stage = Stage("fan", parts=lambda ctx: [], part="fan.part", join=lambda ctx, done: joined.append(done))
    monkeypatch.setitem(PART_STAGES, "fan.part", Stage("fan.part", lambda ctx: None))
    assert run_stage(stage, None, Settings(), lambda *a: None, itertools.count(1)) is None and joined == []


def test_both_contexts_offer_everything_a_stage_may_use():
    from app.stages.base import StageContext
    from app.stages.in_process import LocalContext
    from app.workers.context import JobContext

    wanted = {name for name in vars(StageContext) if not name.startswith("_")} | set(StageContext.__annotations__)
    assert {"store", "progress", "part_keys", "params", "settings"} <= wanted
    for context in (LocalContext, JobContext):
        fields = set(getattr(context, "__dataclass_fields__", {}))
        missing = {name for name in wanted if not hasattr(context, name) and name not in fields}
        assert not missing, (context.__name__, missing)
