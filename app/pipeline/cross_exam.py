"""Linking a later procedure (B) to an earlier one (A) of the same patient, from what each procedure's
own stages stored: Layer 1's documents and descriptors, each procedure's tracks (as Layer 4's inputs,
with views) and its lesions (the within-procedure identity, physician decisions applied).

1. Place: B's frames localized on A's map (`topology.cross.localize_across`), read out as a node-to-node
   correspondence with a confidence per B node.
2. Identity: every (A lesion, B lesion) pair scored and proposed (`identity.cross.cross_pairs`), the
   A lesion placed by A's own Layer 1 and the B lesion by the correspondence.
Nothing here decodes a whole video: the link's cost must stay a fraction of B's own decode."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.pipeline.assemble import registry_nodes
from app.pipeline.identity.candidates import nodes_for_frames
from app.pipeline.identity.cross import CrossIdentityParams, CrossPair, cross_pairs, lesion_input
from app.pipeline.identity.types import IdentityParams, TrackInput
from app.pipeline.topology.cross import CrossLocalization, CrossParams, localize_across
from app.pipeline.topology.params import TopologyParams
from app.pipeline.topology.result import load_node_map

SCHEMA_VERSION = "lesionmap.cross_exam/1"


@dataclass
class LinkResult:
    localization: CrossLocalization
    pairs: list[CrossPair]
    stride_a: int
    stride_b: int
    timings_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"schema": SCHEMA_VERSION, "stride_a": self.stride_a, "stride_b": self.stride_b,
                "correspondence": self.localization.to_dict(), "pairs": [p.to_dict() for p in self.pairs],
                "timings_s": {k: round(v, 3) for k, v in self.timings_s.items()}}


def localize_procedures(doc_a: dict[str, Any], desc_a: np.ndarray, doc_b: dict[str, Any], desc_b: np.ndarray,
                        columns: slice, params: CrossParams | None = None) -> CrossLocalization:
    """B's registry frames on A's map, from the two topology documents and their descriptors."""
    base = TopologyParams.from_json(doc_a["params"]).localization
    seq_step_b = int(doc_b["params"]["localization"]["seq_step"])
    return localize_across(desc_a, load_node_map(doc_a), desc_b, load_node_map(doc_b), base, columns, seq_step_b,
                           int(doc_a["entry_cut"]["registry_index"]), params)


def lesion_inputs(tracks: list[TrackInput], lesions: dict[int, list[int]], nodes: np.ndarray, stride: int
                  ) -> list[TrackInput]:
    """One input per lesion, its frames placed by `nodes` (per registry frame, on A's map)."""
    by_id = {t.track_id: t for t in tracks}
    out = []
    for lesion_id, track_ids in sorted(lesions.items()):
        members = [by_id[t] for t in track_ids if t in by_id]
        if not members:
            continue
        placed = [TrackInput(t.track_id, t.frames, t.outside, t.views, nodes_for_frames(t.frames, nodes, stride),
                             t.boxes) for t in members]
        out.append(lesion_input(lesion_id, placed))
    return out


def link(doc_a: dict[str, Any], desc_a: np.ndarray, doc_b: dict[str, Any], desc_b: np.ndarray, columns: slice,
         tracks_a: list[TrackInput], lesions_a: dict[int, list[int]], tracks_b: list[TrackInput],
         lesions_b: dict[int, list[int]], embedder: Any, params: IdentityParams, verifier: Any = None,
         cross_params: CrossParams | None = None, identity_params: CrossIdentityParams | None = None,
         progress: Callable[[float, str], None] | None = None) -> LinkResult:
    timings: dict[str, float] = {}
    t = time.perf_counter()
    if progress is not None:
        progress(0.0, "localizing the later procedure's frames on the earlier map")
    loc = localize_procedures(doc_a, desc_a, doc_b, desc_b, columns, cross_params)
    timings["localization"] = time.perf_counter() - t
    t = time.perf_counter()
    if progress is not None:
        progress(0.7, "scoring lesion pairs across the two procedures")
    stride_a, stride_b = int(doc_a["stride"]), int(doc_b["stride"])
    la = lesion_inputs(tracks_a, lesions_a, registry_nodes(doc_a), stride_a)
    lb = lesion_inputs(tracks_b, lesions_b, loc.frame_node, stride_b)
    pairs = cross_pairs(la, lb, embedder, params, identity_params, verifier) if la and lb else []
    timings["identity"] = time.perf_counter() - t
    if progress is not None:
        progress(1.0, f"{len(pairs)} lesion pairs")
    return LinkResult(loc, pairs, stride_a, stride_b, timings)
