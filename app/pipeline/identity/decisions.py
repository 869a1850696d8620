"""Physician decisions: an append-only event list; what is in force is replayed from it.

Per pair, confirm and reject push a decision and undo pops the latest one still in force, so undoing a
reject that replaced a confirm brings the confirm back. An undo with nothing to undo is ignored (and
reported), never an error: the log is history, not a command stream to validate after the fact."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from app.pipeline.identity.types import pair_key

ACTIONS = ("confirm", "reject", "undo")


@dataclass(frozen=True)
class DecisionEvent:
    a: int
    b: int
    action: str  # confirm | reject | undo
    user: str
    time: str  # ISO 8601; events are replayed in list order, the caller keeps them in append order
    note: str = ""

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ValueError(f"decision action must be one of {ACTIONS}, got {self.action!r}")
        pair_key(self.a, self.b)

    @property
    def key(self) -> tuple[int, int]:
        return pair_key(self.a, self.b)

    def to_dict(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "action": self.action, "user": self.user,
                "time": self.time, "note": self.note}


@dataclass(frozen=True)
class DecisionState:
    in_force: dict[tuple[int, int], DecisionEvent]  # pair -> the confirm/reject now in force
    order: dict[tuple[int, int], int]  # pair -> position of that event in the log (for replay order)
    ignored_undos: list[int]  # positions of undos that had nothing to undo


def resolve(events: Iterable[DecisionEvent]) -> DecisionState:
    stacks: dict[tuple[int, int], list[tuple[int, DecisionEvent]]] = {}
    ignored: list[int] = []
    for pos, ev in enumerate(events):
        stack = stacks.setdefault(ev.key, [])
        if ev.action == "undo":
            if stack:
                stack.pop()
            else:
                ignored.append(pos)
        else:
            stack.append((pos, ev))
    in_force = {k: s[-1][1] for k, s in stacks.items() if s}
    order = {k: s[-1][0] for k, s in stacks.items() if s}
    return DecisionState(in_force, order, ignored)
