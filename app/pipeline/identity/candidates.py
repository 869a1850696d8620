"""Candidate pairs: every pair of tracks, with the facts that need no appearance model.

Two tracks visible in the same frame show two different lesions by construction (a cannot-link),
unless they are at the same place in that frame: two prompts on one lesion whose tracks reach into
each other's frames (boxes overlapping by at least `same_object_iou`) are one lesion tracked twice,
and a cannot-link there would forbid the one merge that is certain."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from app.pipeline.identity.types import IdentityParams, TrackInput
from app.values import box_iou


@dataclass(frozen=True)
class Candidate:
    a: int
    b: int
    cannot_link_frame: int | None  # first video frame in which both are visible
    gap_frames: int  # video frames between the two visible intervals (0 when they interleave)
    gap_registry: int
    shared_nodes: tuple[int, ...]


def co_visible_frame(a: TrackInput, b: TrackInput,
                     same_object_iou: float = IdentityParams.same_object_iou) -> int | None:
    """First frame in which both are visible at different places (None: never)."""
    both = np.intersect1d(a.visible_frames, b.visible_frames, assume_unique=False)
    if not both.size or a.boxes is None or b.boxes is None:
        return int(both[0]) if both.size else None
    box_a = dict(zip(a.frames.tolist(), np.asarray(a.boxes, dtype=np.float64).reshape(-1, 4), strict=True))
    box_b = dict(zip(b.frames.tolist(), np.asarray(b.boxes, dtype=np.float64).reshape(-1, 4), strict=True))
    apart = [f for f in both.tolist() if box_iou(tuple(box_a[f]), tuple(box_b[f])) < same_object_iou]
    return int(apart[0]) if apart else None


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


def candidate_pairs(tracks: list[TrackInput], stride: int = 1,
                    same_object_iou: float = IdentityParams.same_object_iou) -> list[Candidate]:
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
                cannot_link_frame=co_visible_frame(ta, tb, same_object_iou),
                gap_frames=gap,
                gap_registry=gap // stride,
                shared_nodes=tuple(int(n) for n in np.intersect1d(ta.node_set, tb.node_set)),
            )
        )
    return out


def node_coassignment(nodes_a: np.ndarray, nodes_b: np.ndarray, hops: int,
                      support_share: float = 0.0) -> float | None:
    """Share of each track's placed frames that lie near the other track's place, the weaker direction.

    A track's place is the set of its nodes that hold at least `support_share` of its placed frames: a
    node holding fewer is a mislocalized frame, not where the lesion is, and one stray frame must not
    make a whole neighbourhood "near" (app.synth seed 23: 1 of 45 frames at node 11 made a lesion
    200 mm away look co-located). Per frame of a: closeness = 1 if a node of b's place is within
    `hops` hops, else 0 (no half credit further out: one node of the coarse classical map spans a few
    centimetres, and half credit at two hops let a Layer 2 track of a lesion 126 mm away score 0.64).
    The component is the smaller of a's and b's frame-weighted closeness, not their mean: a short
    track lying wholly near a long track's few stray frames would otherwise score half-way although
    most of the long track is elsewhere (0.59 for lesions 168 mm apart on seed 11). Node ids are
    positions on Layer 1's chain (forward-only mapping grows a linear chain), so hop distance is
    |i - j|. None when either track has no placed frame: there is no node evidence then."""
    pa = nodes_a[nodes_a >= 0]
    pb = nodes_b[nodes_b >= 0]
    if pa.size == 0 or pb.size == 0:
        return None
    ua, ca = np.unique(pa, return_counts=True)
    ub, cb = np.unique(pb, return_counts=True)
    # The most frequent node is always part of the place (a track spread thinly over many nodes).
    place_a = ca >= min(support_share * ca.sum(), ca.max())
    place_b = cb >= min(support_share * cb.sum(), cb.max())
    dist = np.abs(ua[:, None] - ub[None, :])
    near = (dist <= hops).astype(np.float64)
    a_close = float((near[:, place_b].max(axis=1) * ca).sum() / ca.sum())
    b_close = float((near[place_a, :].max(axis=0) * cb).sum() / cb.sum())
    return min(a_close, b_close)


def apparent_sides(track: TrackInput) -> np.ndarray | None:
    """Apparent size (sqrt of box area, px) per frame of the track; None without boxes."""
    if track.boxes is None:
        return None
    boxes = np.asarray(track.boxes, dtype=np.float64).reshape(-1, 4)
    return np.sqrt(np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None))


def near_nodes(track: TrackInput, near_share: float) -> np.ndarray:
    """Layer 1 nodes of the visible frames in which the lesion looks at least `near_share` times as
    large as it ever does in the track (-1 = not placed): where the camera was close to it.

    A lesion is seen from far away for a long time (app.synth at realistic speed: 350-450 frames, the
    camera travelling 60-75 mm towards or away from it), and Layer 1 places the camera, not the lesion:
    the far frames' nodes are where the camera was, tens of millimetres from the lesion, and a short
    track of the same lesion seen close up shares only the close end. The largest apparent size is
    taken over all visible frames, placed or not, so a track whose close frames Layer 1 did not place
    has no place evidence rather than the place of its far frames. All visible frames without boxes."""
    vis = ~track.outside
    if track.nodes is None:
        return np.zeros(0, dtype=np.int64)
    side = apparent_sides(track)
    if side is None or near_share <= 0 or not np.isfinite(side[vis]).any():
        return track.nodes[vis]
    placed = vis & (track.nodes >= 0) & np.isfinite(side)
    if not placed.any():
        return track.nodes[vis]
    near = placed & (side >= near_share * side[placed].max())
    return track.nodes[near]


def node_sizes(track: TrackInput) -> dict[int, float]:
    """Median apparent size (sqrt of box area, px) of the lesion per Layer 1 node, over the visible
    placed frames with a box; empty without nodes or boxes."""
    if track.nodes is None or track.boxes is None:
        return {}
    boxes = np.asarray(track.boxes, dtype=np.float64).reshape(-1, 4)
    side = np.sqrt(np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None))
    ok = (~track.outside) & (track.nodes >= 0) & np.isfinite(side) & (side > 0)
    return {int(n): float(np.median(side[ok & (track.nodes == n)])) for n in np.unique(track.nodes[ok])}


def size_ratio(sizes_a: dict[int, float], sizes_b: dict[int, float]) -> float | None:
    """How differently large the two lesions look from the same place: the larger / smaller median
    apparent size at the node where they agree best. From one camera place one lesion looks as large
    on every pass, while two lesions a few centimetres apart (one node of the coarse map) look several
    times apart in size. The best node, not the mean: a mislocalized frame lands at a node where the
    lesion looks larger or smaller, and only agreement somewhere is asked for. None without a shared
    node."""
    shared = sorted(set(sizes_a) & set(sizes_b))
    if not shared:
        return None
    return min(max(sizes_a[n], sizes_b[n]) / min(sizes_a[n], sizes_b[n]) for n in shared)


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
