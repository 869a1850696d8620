"""Inter-layer linking rules: the node context of a track (Layer 1 -> Layer 2), the per-frame node
arrays Layer 4's co-assignment component reads."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class FrameNodes:
    """Per registry frame: the mapping node that saw it and the node it localizes at (-1: none)."""

    stride: int
    mapping: np.ndarray
    localized: np.ndarray
    variant: str

    @staticmethod
    def from_topology(doc: dict[str, Any], variant: str | None = None) -> FrameNodes:
        size, stride = int(doc["registry"]["size"]), int(doc["stride"])
        mapping = np.full(size, -1, np.int64)
        for node in doc["nodes"]:
            mapping[node["first_registry"]:node["last_registry"] + 1] = node["id"]
        name = variant or doc["adopted_variant"]
        assign = doc["variants"][name]["assignments"]
        query = np.asarray(assign["registry_index"], np.int64)
        node = np.asarray([-1 if n is None else n for n in assign["node"]], np.int64)
        localized = np.full(size, -1, np.int64)
        if query.size:
            # A frame between two queries takes the latest query at or before it.
            pos = np.searchsorted(query, np.arange(size), side="right") - 1
            ok = pos >= 0
            localized[ok] = node[pos[ok]]
        return FrameNodes(stride, mapping, localized, name)

    def at(self, video_frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = np.clip(np.rint(np.asarray(video_frames) / self.stride).astype(np.int64), 0, self.mapping.size - 1)
        return self.mapping[r], self.localized[r]


def frame_nodes_of(topology: dict[str, Any] | None) -> FrameNodes | None:
    """The node lookup of a topology document; None before Layer 1 saved one."""
    return None if topology is None else FrameNodes.from_topology(topology)


def node_context(frame_nodes: FrameNodes | None, video_frames: list[int]) -> dict[str, Any]:
    """Which nodes a track's frames belong to: by mapping membership and by localization."""
    if frame_nodes is None or not video_frames:
        return {}
    mapping, localized = frame_nodes.at(np.asarray(video_frames))
    loc = Counter(int(n) for n in localized if n >= 0)
    dominant = loc.most_common(1)[0][0] if loc else None
    return {
        "variant": frame_nodes.variant,
        "mapping_nodes": sorted({int(n) for n in mapping if n >= 0}),
        "localized_nodes": sorted(loc),
        "localized_counts": {str(k): v for k, v in sorted(loc.items())},
        "localized_fraction": round(sum(loc.values()) / len(video_frames), 4),
        "dominant_node": dominant,
    }
