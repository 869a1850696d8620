"""Candidate pairs: every pair of tracks, with the facts that need no appearance model.

Two tracks visible in the same frame show two different lesions by construction (a cannot-link)."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from app.pipeline.identity.types import TrackInput


@dataclass(frozen=True)
class Candidate:
    a: int
    b: int
    cannot_link_frame: int | None  # first video frame in which both are visible
    gap_frames: int  # video frames between the two visible intervals (0 when they interleave)
    gap_registry: int
    shared_nodes: tuple[int, ...]


def co_visible_frame(a: TrackInput, b: TrackInput) -> int | None:
    both = np.intersect1d(a.visible_frames, b.visible_frames, assume_unique=False)
    return int(both[0]) if both.size else None


def temporal_gap(a: TrackInput, b: TrackInput) -> int:
    """Video frames between the end of the earlier visible interval and the start of the later one."""
    va, vb = a.visible_frames, b.visible_frames
    if va.size == 0 or vb.size == 0:
        return 0
    if va[-1] < vb[0]:
        return int(vb[0] - va[-1])
    if vb[-1] < va[0]:
        return int(va[0] - vb[-1])
    return 0


def candidate_pairs(tracks: list[TrackInput], stride: int = 1) -> list[Candidate]:
    """All pairs (a < b by track id), in id order."""
    if stride < 1:
        raise ValueError("stride must be >= 1")
    ordered = sorted(tracks, key=lambda t: t.track_id)
    ids = [t.track_id for t in ordered]
    if len(set(ids)) != len(ids):
        raise ValueError("track ids must be unique")
    out = []
    for ta, tb in combinations(ordered, 2):
        gap = temporal_gap(ta, tb)
        out.append(
            Candidate(
                a=ta.track_id,
                b=tb.track_id,
                cannot_link_frame=co_visible_frame(ta, tb),
                gap_frames=gap,
                gap_registry=gap // stride,
                shared_nodes=tuple(int(n) for n in np.intersect1d(ta.node_set, tb.node_set)),
            )
        )
    return out


def node_coassignment(nodes_a: np.ndarray, nodes_b: np.ndarray, hops: int) -> float | None:
    """Symmetric share of each track's placed frames that lie near the other track's nodes.

    Per frame of a: closeness = 1 if some node of b is within `hops` hops, falling linearly to 0 at
    hops + 2; the component is the mean of a's and b's frame-weighted closeness. Node ids are positions
    on Layer 1's chain (forward-only mapping grows a linear chain), so hop distance is |i - j|.
    None when either track has no placed frame: there is no node evidence then."""
    pa = nodes_a[nodes_a >= 0]
    pb = nodes_b[nodes_b >= 0]
    if pa.size == 0 or pb.size == 0:
        return None
    ua, ca = np.unique(pa, return_counts=True)
    ub, cb = np.unique(pb, return_counts=True)
    dist = np.abs(ua[:, None] - ub[None, :])
    near = np.clip((hops + 2 - dist) / 2.0, 0.0, 1.0)  # 1 within `hops`, 0.5 at hops+1, 0 beyond
    a_close = float((near.max(axis=1) * ca).sum() / ca.sum())
    b_close = float((near.max(axis=0) * cb).sum() / cb.sum())
    return 0.5 * (a_close + b_close)


def temporal_component(gap_registry: int, scale: float) -> float:
    return float(np.exp(-max(gap_registry, 0) / scale))


def nodes_for_frames(frames: np.ndarray, registry_nodes: np.ndarray, stride: int) -> np.ndarray:
    """Layer 1 node per video frame, from its per-registry-index node array (-1 = not localized).

    A video frame between two registry frames takes the node of the registry frame at or before it."""
    frames = np.asarray(frames, dtype=np.int64)
    registry_nodes = np.asarray(registry_nodes, dtype=np.int64)
    r = frames // stride
    out = np.full(frames.shape, -1, dtype=np.int64)
    ok = (r >= 0) & (r < registry_nodes.size)
    out[ok] = registry_nodes[r[ok]]
    return out


def combine_assignments(mapping: np.ndarray, localized: np.ndarray, entry_nodes: int | None) -> np.ndarray:
    """One node per registry frame from Layer 1's two phases.

    The localization-phase node wins where the frame was localized; otherwise the mapping membership is
    used when it is an entry-map node (< entry_nodes), because withdrawal-phase mapping nodes are new
    chain nodes that cannot coincide with the insertion nodes a revisit would share."""
    mapping = np.asarray(mapping, dtype=np.int64)
    localized = np.asarray(localized, dtype=np.int64)
    out = np.where(localized >= 0, localized, -1)
    fallback = mapping >= 0
    if entry_nodes is not None:
        fallback &= mapping < entry_nodes
    return np.where(out >= 0, out, np.where(fallback, mapping, -1))
