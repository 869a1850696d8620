"""Where else a track's lesion appears: the frames to look in, what is compared there, and the score.

Where to look. Layer 1 places the camera at every registry frame; the frames it places at (or within
`place_hops` of) the track's place, the nodes of the track's near frames, are where the scope passed
the lesion again, so they are searched first, then the rest of the video at an even stride. Both sets
are thinned evenly to a frame budget, which bounds the cost whatever the video's length: an appearance
at realistic speed lasts tens to hundreds of frames, so a few samples of it are enough.

What is compared. A `Scanner` (the NanoTrack backbone, app/engines/tracker/nanotrack_scan.py) turns
the track's views into templates and correlates them with a whole frame at a few apparent sizes around
the track's, giving the best-matching boxes of the frame. Each box is scored like a Layer 4 pair: an
appearance term (the best template similarity, ramped), a place term (1 when Layer 1 puts the frame at
the track's place, 0 elsewhere, absent when the frame is not placed) and a size term (how much larger
or smaller the box is than the lesion looked from that place). Hits at frames the lesion is already
tracked in, or in a box another track holds, are dropped: those are seen already.

One appearance gives hits over many frames: they are reduced to their best (a hit within
`cluster_frames` of a better one is the same sighting), and only the best `max_proposals` are kept.
A hit that sits at one place on the screen in several sightings is the screen's (the field of view's
corner, an overlay), not the colon's. A place a physician dismissed (a frame within `cluster_frames` of a dismissed proposal's) is never
proposed again."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from app.pipeline.identity.candidates import near_nodes, node_sizes
from app.pipeline.identity.types import TrackInput
from app.values import Box, box_iou


@dataclass(frozen=True)
class ProposalParams:
    place_hops: int = 1                  # a frame within this many nodes of the track's place is at it
    near_share: float = 0.7              # the track's place: nodes of frames where it looks >= this of its largest
    place_frames: int = 120              # budget: frames searched at the track's place
    stride_frames: int = 40              # budget: frames searched over the rest of the video
    refine_frames: int = 3               # around each of the best sightings, frames searched again (each side)
    refine_best: int = 6                 # how many sightings are refined
    exclude_gap: int = 10                # registry frames each side of the track's own visible frames not searched
    sizes: tuple[float, ...] = (0.5, 0.7, 1.0, 1.4)  # box sizes tried, times the track's largest view's
    appearance_floor: float = 0.45       # template similarity ramped from [floor, ceiling] to [0, 1]
    appearance_ceiling: float = 0.75
    size_tolerance: float = 1.5          # size term 1 up to this larger/smaller ratio, 0 at size_ratio_max
    size_ratio_max: float = 3.0
    weight_appearance: float = 0.6
    weight_place: float = 0.25
    weight_size: float = 0.15
    min_score: float = 0.55              # weaker hits are not proposed (set on seeds 71, 73)
    covered_iou: float = 0.3             # a hit overlapping a tracked box this much is seen already
    cluster_frames: int = 25             # registry frames: hits closer than this are one sighting
    max_proposals: int = 5

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class Hit:
    """A box in a frame that looks like the track's lesion, with the template similarity."""

    box: Box
    similarity: float


class Scanner(Protocol):
    """The appearance model of the search."""

    name: str
    version: str

    def templates(self, rgb: np.ndarray, box: Box) -> np.ndarray:
        """The look of the lesion boxed in one frame (one or more template arrays, stacked)."""

    def scan(self, rgb: np.ndarray, templates: np.ndarray, sizes: Sequence[tuple[float, float]], top: int
             ) -> list[Hit]:
        """The `top` best-matching boxes of a whole frame, of the box sizes (width, height) `sizes`."""


@dataclass
class SearchTrack:
    """One track as the search reads it: Layer 1 and 2's facts (`track`) and the frames its views are
    cut from, at source size (RGB), with their boxes."""

    track: TrackInput
    view_frames: list[tuple[np.ndarray, Box]]


@dataclass(frozen=True)
class Proposal:
    track_id: int
    frame: int                # video frame
    box: Box
    score: float
    components: dict[str, float | None] = field(default_factory=dict)
    node: int | None = None   # Layer 1's node at the frame (None: not placed)

    def to_dict(self) -> dict[str, Any]:
        return {"track_id": self.track_id, "frame": self.frame, "box": [round(float(v), 2) for v in self.box],
                "score": round(self.score, 4), "node": self.node,
                "components": {k: None if v is None else round(float(v), 4) for k, v in self.components.items()}}


def _visible(track: TrackInput) -> np.ndarray:
    return track.frames[~track.outside]


def track_place(track: TrackInput, params: ProposalParams) -> set[int]:
    near = near_nodes(track, params.near_share)
    return {int(n) for n in near if n >= 0}


def _even(items: Sequence[int], budget: int) -> list[int]:
    if len(items) <= budget:
        return list(items)
    if budget <= 0:
        return []
    picks = np.unique(np.linspace(0, len(items) - 1, budget).round().astype(int))
    return [items[i] for i in picks]


def candidate_frames(track: TrackInput, registry_nodes: np.ndarray | None, stride: int, registry_count: int,
                     params: ProposalParams) -> tuple[list[int], list[int]]:
    """(the video frames at the track's place, the rest at an even stride), each within its budget,
    outside the track's own visible frames and `exclude_gap` around them."""
    excluded = np.zeros(registry_count, bool)
    for f in _visible(track).tolist():
        r = f // stride
        excluded[max(0, r - params.exclude_gap):min(registry_count, r + params.exclude_gap + 1)] = True
    open_frames = np.flatnonzero(~excluded)
    place = track_place(track, params)
    at_place = np.zeros(registry_count, bool)
    if place and registry_nodes is not None and len(registry_nodes) == registry_count:
        near = np.zeros(int(max(registry_nodes.max(initial=-1), max(place))) + params.place_hops + 2, bool)
        for n in place:
            near[max(0, n - params.place_hops):n + params.place_hops + 1] = True
        placed = registry_nodes >= 0
        at_place[placed] = near[np.minimum(registry_nodes[placed], len(near) - 1)]
    first = [int(r) for r in open_frames if at_place[r]]
    rest = [int(r) for r in open_frames if not at_place[r]]
    return ([r * stride for r in _even(first, params.place_frames)],
            [r * stride for r in _even(rest, params.stride_frames)])


def _ramp(x: float, lo: float, hi: float) -> float:
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0)) if hi > lo else float(x >= hi)


def _side(box: Box) -> float:
    return float(np.sqrt(max(0.0, box[2] - box[0]) * max(0.0, box[3] - box[1])))


class _Scorer:
    """The score of a hit, from the track's place and its sizes per node."""

    def __init__(self, track: TrackInput, registry_nodes: np.ndarray | None, stride: int, params: ProposalParams):
        self.params, self.stride, self.nodes = params, stride, registry_nodes
        self.place = track_place(track, params)
        self.sizes = node_sizes(track)
        visible = ~track.outside
        sides = [_side(tuple(b)) for b in np.asarray(track.boxes)[visible]] if track.boxes is not None else []
        self.largest = max(sides) if sides else 0.0

    def node_at(self, frame: int) -> int | None:
        r = frame // self.stride
        if self.nodes is None or not 0 <= r < len(self.nodes) or self.nodes[r] < 0:
            return None
        return int(self.nodes[r])

    def __call__(self, frame: int, hit: Hit) -> tuple[float, dict[str, float | None], int | None]:
        p = self.params
        node = self.node_at(frame)
        appearance = _ramp(hit.similarity, p.appearance_floor, p.appearance_ceiling)
        place = None
        if node is not None and self.place:
            place = float(min(abs(node - n) for n in self.place) <= p.place_hops)
        # Seen again from the same place the lesion looks as large as it did there; elsewhere only the
        # track's largest size says anything.
        expected = self.sizes.get(node, self.largest) if node is not None else self.largest
        ratio = None
        size = None
        if expected > 0 and _side(hit.box) > 0:
            ratio = max(_side(hit.box), expected) / min(_side(hit.box), expected)
            size = 1.0 - _ramp(ratio, p.size_tolerance, p.size_ratio_max)
        terms = [(p.weight_appearance, appearance), (p.weight_place, place), (p.weight_size, size)]
        weight = sum(w for w, v in terms if v is not None)
        score = sum(w * v for w, v in terms if v is not None) / weight if weight else 0.0
        if appearance <= 0:
            score = min(score, p.min_score - 1e-6)  # place and size alone never propose
        return score, {"appearance": appearance, "place": place, "size": size, "similarity": hit.similarity,
                       "size_ratio": ratio}, node


def _covered(frame: int, box: Box, covered: dict[int, list[Box]], iou: float) -> bool:
    return any(box_iou(box, other) >= iou for other in covered.get(frame, ()))


def _dismissed(frame: int, dismissed: Iterable[int], window: int) -> bool:
    return any(abs(frame - d) <= window for d in dismissed)


FrameSource = Callable[[Sequence[int]], Iterator[tuple[int, np.ndarray]]]


def search_track(target: SearchTrack, frames: FrameSource, scanner: Scanner, registry_nodes: np.ndarray | None,
                 stride: int, registry_count: int, params: ProposalParams = ProposalParams(),
                 covered: dict[int, list[Box]] | None = None, dismissed: Sequence[int] = (),
                 progress: Callable[[int, int], None] | None = None) -> list[Proposal]:
    """The best sightings of `target`'s lesion outside its own track, best first.

    `frames(indices)` yields (video frame, RGB at source size) for the asked frames, in any order;
    `covered`: boxes per video frame already tracked (every track's); `dismissed`: video frames of
    proposals a physician dismissed for this track's lesion."""
    track = target.track
    covered = covered or {}
    if not target.view_frames:
        return []
    templates = np.concatenate([scanner.templates(rgb, box) for rgb, box in target.view_frames])
    scorer = _Scorer(track, registry_nodes, stride, params)
    # The boxes tried keep the shape of the view where the lesion looked largest.
    x0, y0, x1, y1 = max((box for _, box in target.view_frames), key=_side)
    sizes = [((x1 - x0) * s, (y1 - y0) * s) for s in params.sizes]
    window = params.cluster_frames * stride
    found: dict[int, tuple[float, dict[str, float | None], int | None, Hit]] = {}

    def look(wanted: Sequence[int], done: int, total: int) -> None:
        wanted = sorted(f for f in set(wanted) if f not in found and not _dismissed(f, dismissed, window))
        for i, (frame, rgb) in enumerate(frames(wanted)):
            best = None
            for hit in scanner.scan(rgb, templates, sizes, top=3):
                if _covered(frame, hit.box, covered, params.covered_iou):
                    continue
                scored = (*scorer(frame, hit), hit)
                if best is None or scored[0] > best[0]:
                    best = scored
            if best is not None:
                found[frame] = best
            if progress is not None:
                progress(done + i + 1, total)

    at_place, rest = candidate_frames(track, registry_nodes, stride, registry_count, params)
    first = at_place + rest
    refine_total = params.refine_best * params.refine_frames * 2
    total = len(first) + refine_total
    look(first, 0, total)
    # The coarse samples of a sighting may miss the frames where the lesion is largest: search a few
    # frames each side of the best sightings again.
    best = _sightings(found, params.min_score, window)[:params.refine_best]
    step = max(1, stride)
    around = [f + k * step for f, *_ in best for k in range(-params.refine_frames, params.refine_frames + 1)
              if k and 0 <= f + k * step < registry_count * stride]
    visible = set(_visible(track).tolist())
    look([f for f in around if f not in visible], len(first), total)
    return [Proposal(track.track_id, f, hit.box, score, components, node)
            for f, score, components, node, hit in _sightings(found, params.min_score, window)[:params.max_proposals]]


def _fixed_on_screen(found: dict, window: int, near: float = 0.25, repeats: int = 3) -> set[int]:
    """Frames whose hit sits where hits of `repeats` or more other sightings sit too (centres within
    `near` of the box's side): a pattern fixed to the screen (the corner of the scope's field of view,
    an overlay's text), not to the colon. Between two sightings of a lesion the camera moves, and the
    lesion with it."""
    frames = np.array(sorted(found), np.int64)
    if not frames.size:
        return set()
    boxes = np.array([found[f][3].box for f in frames.tolist()], np.float64)
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    reach = near * np.maximum(np.sqrt(np.clip(boxes[:, 2] - boxes[:, 0], 0, None)
                                      * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)), 1.0)
    close = np.linalg.norm(centres[:, None] - centres[None], axis=2) <= reach[:, None]
    apart = np.abs(frames[:, None] - frames[None]) > window
    out = set()
    for i, f in enumerate(frames.tolist()):
        if len(_spread(frames[close[i] & apart[i]].tolist(), window)) >= repeats:
            out.add(f)
    return out


def _spread(frames: list[int], window: int) -> list[int]:
    """The frames more than `window` apart from the one kept before (in order)."""
    kept: list[int] = []
    for f in frames:
        if not kept or f - kept[-1] > window:
            kept.append(f)
    return kept


def _sightings(found: dict, min_score: float, window: int) -> list[tuple]:
    """One hit per sighting, best first: a hit within `window` frames of a better kept one is dropped,
    and so is a pattern fixed to the screen."""
    fixed = _fixed_on_screen(found, window)
    ranked = sorted(((f, *v) for f, v in found.items() if v[0] >= min_score and f not in fixed),
                    key=lambda x: (-x[1], x[0]))
    kept: list[tuple] = []
    for item in ranked:
        if all(abs(item[0] - k[0]) > window for k in kept):
            kept.append(item)
    return kept
