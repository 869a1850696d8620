"""TopologyResult: everything Layer 1 produced, its JSON document and its stored artifacts."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.pipeline.fov import FovMask
from app.pipeline.registry import FrameRegistry
from app.pipeline.topology.calibrate import Calibration
from app.pipeline.topology.mapping import NodeMap, mapping_revisits
from app.pipeline.topology.params import TopologyParams
from app.pipeline.topology.variants import ADOPTED, VariantResult

SCHEMA_VERSION = "lesionmap.topology/1"
# The files of a topology run, in whatever folder a store gives it.
DOCUMENT, DESCRIPTORS = "topology.json", "descriptors.npz"


@dataclass
class TopologyResult:
    registry: FrameRegistry
    fov: FovMask
    params: TopologyParams            # with the recalibrated thresholds filled in
    calibration: Calibration
    descriptor_info: dict[str, Any]
    descriptors: np.ndarray           # (R, D) float32, unit rows
    node_map: NodeMap
    cut: int                          # registry index of the entry cut
    cut_source: str                   # "median" or "physician"
    variants: dict[str, VariantResult]
    timings_s: dict[str, float] = field(default_factory=dict)

    # ---- what Layer 4 and the UI read ----
    def mapping_node_of_frame(self) -> np.ndarray:
        """(R,) node whose proto-node saw each registry frame during mapping, -1 for none/rejects."""
        return self.node_map.members.copy()

    def node_of_frame(self, variant: str = ADOPTED) -> np.ndarray:
        """(R,) node each registry frame is localized at in `variant`, -1 where not localized.
        With query_step > 1 a frame takes the assignment of the latest query at or before it."""
        loc = self.variants[variant].localization
        out = np.full(self.registry.size, -1, np.int64)
        if loc.query.size:
            pos = np.searchsorted(loc.query, np.arange(self.registry.size), side="right") - 1
            ok = pos >= 0
            out[ok] = loc.node[pos[ok]]
        return out

    # ---- documents ----
    def to_json(self) -> dict[str, Any]:
        s = self.registry.stride
        growth = self.node_map.growth
        step = max(1, growth.size // 2000)        # the plot needs shape, not every frame
        idx = np.unique(np.r_[np.arange(0, growth.size, step), growth.size - 1]) if growth.size else growth
        maps = self.node_map.to_json(s)
        return {
            "schema": SCHEMA_VERSION,
            "registry": self.registry.to_json(),
            "stride": s,
            "fov": self.fov.to_json(),
            "descriptor": self.descriptor_info,
            "params": self.params.to_json(),
            "calibration": self.calibration.to_json(),
            "nodes": maps["nodes"],
            "rejected": maps["rejected"],
            "mapping": {"nodes": len(self.node_map.nodes), "rejected": len(self.node_map.rejects),
                        "revisits": mapping_revisits(self.node_map)},
            "node_growth": {"registry_index": idx.tolist(), "video_frame": (idx * s).tolist(),
                            "nodes": growth[idx].tolist()},
            "entry_cut": {"video_frame": self.cut * s, "registry_index": self.cut, "source": self.cut_source},
            "adopted_variant": ADOPTED,
            "variants": {k: v.to_json(s, self.params.revisit_gap) for k, v in self.variants.items()},
            "variant_table": [{"variant": k, **v.summary.to_json()} for k, v in self.variants.items()],
            "timings_s": {k: round(v, 3) for k, v in self.timings_s.items()},
        }

    def save(self, out_dir: Path) -> dict[str, Path]:
        """topology.json (the document), descriptors.npz and node_map.json (for relocalize)."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        paths = {"topology": out_dir / DOCUMENT, "descriptors": out_dir / DESCRIPTORS,
                 "fov": out_dir / "fov_mask.npz"}
        paths["topology"].write_text(json.dumps(self.to_json(), separators=(",", ":")))
        save_descriptors(paths["descriptors"], self.descriptors, self.registry)
        np.savez_compressed(paths["fov"], mask=self.fov.mask)
        return paths


def save_descriptors(path: Path, descriptors: np.ndarray, registry: FrameRegistry) -> None:
    np.savez_compressed(path, descriptors=descriptors.astype(np.float32), stride=registry.stride,
                        timestamps=registry.timestamps)


def load_descriptors(path: Path) -> np.ndarray:
    with np.load(path) as z:
        d = z["descriptors"].astype(np.float32)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    return d


def read_document(directory: Path) -> dict[str, Any] | None:
    """The topology document saved in `directory`, or None where no run saved one."""
    path = Path(directory) / DOCUMENT
    return json.loads(path.read_text()) if path.is_file() else None


def load_node_map(topology_doc: dict[str, Any]) -> NodeMap:
    """The node map from a topology.json document (for relocalize with a new cut)."""
    return NodeMap.from_json({"nodes": topology_doc["nodes"], "rejected": topology_doc["rejected"]},
                             topology_doc["registry"]["size"])
