"""Move the entry cut of a finished topology run: only localization runs again, from the stored
descriptors and node map (what the physician's drag of the cut in the timeline triggers)."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.pipeline.topology.params import TopologyParams
from app.pipeline.topology.result import load_node_map
from app.pipeline.topology.variants import relocalize


def recut(doc: dict[str, Any], descriptors: np.ndarray, cut_frame: int) -> dict[str, Any]:
    """A new topology document with the entry cut at `cut_frame` (a video frame) and fresh variants."""
    stride, size = int(doc["stride"]), int(doc["registry"]["size"])
    if descriptors.shape[0] != size:
        raise ValueError(f"descriptors hold {descriptors.shape[0]} frames but the map has {size}")
    params = TopologyParams.from_json(doc["params"])
    cut = min(max(int(round(cut_frame / stride)), 0), size - 1)
    variants = relocalize(descriptors, load_node_map(doc), cut, params.localization, params.revisit_gap)
    new = dict(doc)
    new["params"] = {**doc["params"], "entry_cut_frame": cut * stride}
    new["entry_cut"] = {"video_frame": cut * stride, "registry_index": cut, "source": "physician"}
    new["variants"] = {k: v.to_json(stride, params.revisit_gap) for k, v in variants.items()}
    new["variant_table"] = [{"variant": k, **v.summary.to_json()} for k, v in variants.items()]
    return new
