"""Lesions: clusters of tracks joined by physician confirmations and auto-merges (union-find).

Rules:
- Joining edges, in order: physician confirmations (in log order), then auto-merge proposals by
  descending score (ties by pair). Higher-confidence edges go first so that, when two edges would
  together join across a constraint, the weaker one is the one refused.
- Constraints: cannot-links (co-visible tracks) and physician rejections. An edge is refused when ANY
  track of one cluster is constrained against ANY track of the other, not only the edge's own pair;
  the refusal is reported (`blocked`) with the constraint that caused it.
- A physician confirmation of a cannot-link pair is refused too: two tracks visible in the same frame
  cannot be one lesion, and the conflict is shown rather than hidden.
- Lesion id = the smallest track id in the cluster. Track ids are stable across re-runs of this stage,
  so lesion ids are too; a merge keeps the smaller id, a split (undo) gives the split-off part the
  smallest id among its own tracks. Recomputed from scratch on every decision."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from app.pipeline.identity.decisions import DecisionEvent, DecisionState, resolve
from app.pipeline.identity.types import PairScore, pair_key


@dataclass
class Lesion:
    lesion_id: int
    tracks: list[int]
    edges: list[dict[str, Any]] = field(default_factory=list)  # the joins that built it

    def to_dict(self) -> dict[str, Any]:
        return {"lesion_id": self.lesion_id, "tracks": list(self.tracks), "n_tracks": len(self.tracks),
                "edges": list(self.edges)}


@dataclass
class Clustering:
    lesions: list[Lesion]
    track_lesion: dict[int, int]
    blocked: list[dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        return {"lesions": [les.to_dict() for les in self.lesions], "blocked": list(self.blocked)}


class _UnionFind:
    def __init__(self, items: Iterable[int]) -> None:
        self.parent = {i: i for i in items}
        self.members = {i: {i} for i in self.parent}

    def find(self, x: int) -> int:
        root = x
        while self.parent[root] != root:
            root = self.parent[root]
        while self.parent[x] != root:
            self.parent[x], x = root, self.parent[x]
        return root

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return
        if len(self.members[ra]) < len(self.members[rb]):
            ra, rb = rb, ra
        self.parent[rb] = ra
        self.members[ra] |= self.members.pop(rb)


def cluster_tracks(track_ids: Iterable[int], pairs: Iterable[PairScore],
                   decisions: Iterable[DecisionEvent] | DecisionState = ()) -> Clustering:
    ids = sorted(set(int(t) for t in track_ids))
    state = decisions if isinstance(decisions, DecisionState) else resolve(decisions)
    pairs = list(pairs)
    known = set(ids)

    constraint: dict[tuple[int, int], str] = {}
    for p in pairs:
        if p.cannot_link_frame is not None:
            constraint[pair_key(p.a, p.b)] = f"cannot-link: co-visible in frame {p.cannot_link_frame}"
    for key, ev in state.in_force.items():
        if ev.action == "reject":
            constraint.setdefault(key, f"physician rejection by {ev.user} at {ev.time}")
    against: dict[int, set[int]] = {i: set() for i in ids}
    for a, b in constraint:
        if a in known and b in known:
            against[a].add(b)
            against[b].add(a)

    confirms = sorted((state.order[k], k, ev) for k, ev in state.in_force.items() if ev.action == "confirm")
    edges: list[tuple[tuple[int, int], dict[str, Any]]] = [
        (k, {"a": k[0], "b": k[1], "source": "physician", "user": ev.user, "time": ev.time})
        for _, k, ev in confirms
    ]
    decided = set(state.in_force)
    autos = sorted((p for p in pairs if p.proposal == "auto-merge" and pair_key(p.a, p.b) not in decided),
                   key=lambda p: (-p.score, pair_key(p.a, p.b)))
    edges += [(pair_key(p.a, p.b), {"a": min(p.a, p.b), "b": max(p.a, p.b), "source": "auto-merge",
                                    "score": round(float(p.score), 6)}) for p in autos]

    uf = _UnionFind(ids)
    used: dict[int, list[dict[str, Any]]] = {}
    blocked: list[dict[str, Any]] = []
    for (a, b), info in edges:
        if a not in known or b not in known:
            blocked.append({**info, "reason": "unknown track"})
            continue
        ra, rb = uf.find(a), uf.find(b)
        if ra == rb:
            used.setdefault(ra, []).append(info)
            continue
        hit = _crossing_constraint(uf.members[ra], uf.members[rb], against)
        if hit is not None:
            why = constraint[pair_key(*hit)]
            blocked.append({**info, "reason": f"would join tracks {hit[0]} and {hit[1]} ({why})"})
            continue
        carried = used.pop(ra, []) + used.pop(rb, [])
        uf.union(a, b)
        used[uf.find(a)] = carried + [info]

    lesions = []
    for root, members in uf.members.items():
        tracks = sorted(members)
        lesions.append(Lesion(lesion_id=tracks[0], tracks=tracks, edges=used.get(root, [])))
    lesions.sort(key=lambda les: les.lesion_id)
    track_lesion = {t: les.lesion_id for les in lesions for t in les.tracks}
    return Clustering(lesions, track_lesion, blocked)


def _crossing_constraint(ma: set[int], mb: set[int], against: dict[int, set[int]]) -> tuple[int, int] | None:
    small, large = (ma, mb) if len(ma) <= len(mb) else (mb, ma)
    for x in sorted(small):
        hits = against[x] & large
        if hits:
            y = min(hits)
            return (min(x, y), max(x, y))
    return None
