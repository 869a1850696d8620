"""Forward-only topological mapping (ColonMapper's per-frame state machine).

Each registry frame is compared only with the current proto-node; a closed node is never touched
again. That is why mapping alone can never produce a revisit: node ids increase with time and every
frame belongs to at most the one node that was open when it arrived."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class MappingParams:
    tau_s: float = 0.9              # redundancy threshold on cosine similarity (recalibrated per run)
    max_skipped: int = 7            # redundant frames before a forced verification (Endomapper 7, C3VD 10)
    min_update_gap: int = 3         # a new view needs > this many frames since the last update
    min_views: int = 3              # fewer views at closing -> rejected proto-node
    max_views: int = 10             # a node closes once it holds this many views


@dataclass
class Node:
    id: int
    views: list[int]                # registry indices of the views, increasing
    closed_by: str = ""             # why the proto-node closed: verify_failed | too_close | full | end

    @property
    def first(self) -> int:
        return self.views[0]

    @property
    def last(self) -> int:
        return self.views[-1]


@dataclass
class NodeMap:
    nodes: list[Node]               # accepted nodes, ids 0..N-1 in creation order (a linear chain)
    rejects: list[Node]             # proto-nodes closed with too few views (ids in their own sequence)
    growth: np.ndarray              # (R,) node count after each registry frame
    members: np.ndarray             # (R,) accepted node whose proto-node saw the frame, -1 otherwise
    params: MappingParams = field(default_factory=MappingParams)

    def view_matrix(self, descriptors: np.ndarray, node_ids: list[int] | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Stacked view descriptors and the node index (position in node_ids) each row belongs to."""
        ids = range(len(self.nodes)) if node_ids is None else node_ids
        rows, owner = [], []
        for pos, nid in enumerate(ids):
            rows.extend(self.nodes[nid].views)
            owner.extend([pos] * len(self.nodes[nid].views))
        return descriptors[np.asarray(rows, dtype=np.int64)], np.asarray(owner, dtype=np.int64)

    def to_json(self, stride: int) -> dict[str, Any]:
        def one(n: Node) -> dict[str, Any]:
            return {"id": n.id, "first_frame": n.first * stride, "last_frame": n.last * stride,
                    "first_registry": n.first, "last_registry": n.last,
                    "view_frames": [v * stride for v in n.views], "view_registry": list(n.views),
                    "closed_by": n.closed_by}
        return {"nodes": [one(n) for n in self.nodes], "rejected": [one(n) for n in self.rejects]}

    @staticmethod
    def from_json(doc: dict[str, Any], size: int, params: MappingParams | None = None) -> NodeMap:
        nodes = [Node(d["id"], list(d["view_registry"]), d.get("closed_by", "")) for d in doc["nodes"]]
        rejects = [Node(d["id"], list(d["view_registry"]), d.get("closed_by", "")) for d in doc["rejected"]]
        members = np.full(size, -1, np.int64)
        growth = np.zeros(size, np.int64)
        for n in nodes:
            members[n.first:n.last + 1] = n.id
            growth[n.last:] += 1
        return NodeMap(nodes, rejects, growth, members, params or MappingParams())


def build_map(descriptors: np.ndarray, verify: Callable[[int, int], bool],
              params: MappingParams = MappingParams(),
              progress: Callable[[int], None] | None = None) -> NodeMap:
    """Run the state machine over registry frames 0..R-1.

    descriptors: (R, D) unit rows. verify(i, ref) is the geometric test between frame i and the proto-
    node's reference view (its first view); it is called only where the state machine needs it."""
    size = descriptors.shape[0]
    nodes: list[Node] = []
    rejects: list[Node] = []
    growth = np.zeros(size, np.int64)
    members = np.full(size, -1, np.int64)
    proto: list[int] = []
    seen_from = 0                   # first frame the current proto-node is responsible for
    skipped = 0
    last_update = -1

    def close(reason: str, end: int) -> None:
        nonlocal proto
        if len(proto) >= params.min_views:
            members[seen_from:end + 1] = len(nodes)
            nodes.append(Node(len(nodes), proto, reason))
        else:
            rejects.append(Node(len(rejects), proto, reason))
        proto = []

    for i in range(size):
        if progress is not None and i % 1024 == 0:
            progress(i)
        if not proto:
            proto, seen_from, skipped, last_update = [i], i, 0, i
            growth[i] = len(nodes)
            continue
        sims = descriptors[proto] @ descriptors[i]
        if float(sims.max()) > params.tau_s:
            skipped += 1
            if skipped >= params.max_skipped:
                skipped = 0
                if verify(i, proto[0]):
                    proto.append(i)
                    last_update = i
                else:
                    close("verify_failed", i - 1)   # the frame that closed a node is not used
        elif i - last_update > params.min_update_gap and verify(i, proto[0]):
            proto.append(i)
            last_update, skipped = i, 0
        else:
            # not redundant and either unverified or too soon after the last view (walls, water)
            close("too_close" if i - last_update <= params.min_update_gap else "verify_failed", i - 1)
        if len(proto) >= params.max_views:
            close("full", i)
        growth[i] = len(nodes)
    if proto:
        close("end", size - 1)
        growth[-1] = len(nodes)
    return NodeMap(nodes, rejects, growth, members, params)


def mapping_revisits(node_map: NodeMap) -> int:
    """Frames the mapping itself assigns to a node created before a later node: always 0 by construction
    (checked, not assumed, by tests and recorded with every run)."""
    m = node_map.members
    assigned = m[m >= 0]
    if assigned.size < 2:
        return 0
    return int((np.diff(assigned) < 0).sum())
