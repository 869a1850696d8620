"""The shapes Layer 4 takes and gives. Frame numbers are VIDEO frame indices; gaps are in registry frames."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

PROPOSALS = ("auto-merge", "review", "reject")
# Settings fields named `identity_<field>` set the IdentityParams field of that name (from_settings).
SETTING_PREFIX = "identity_"


@dataclass(frozen=True)
class IdentityParams:
    """Every constant of the identity stage; its values are written with every result.

    Score = weighted mean of the available components (a component with no evidence, e.g. the node
    component of a track that was never localized, drops out and the other weights are renormalised:
    missing evidence is not negative evidence)."""

    weight_appearance: float = 0.6
    weight_node: float = 0.25
    weight_temporal: float = 0.15
    merge_threshold: float = 0.5
    reject_threshold: float = 0.35
    # Appearance: the (weighted mean) Bhattacharyya coefficient of the colour/texture histograms is mapped
    # linearly from [hist_floor, hist_ceiling] onto [0, 1]; lesion crops of different lesions share most
    # of their colour mass, so the raw coefficient is rarely below 0.6 and needs this ramp. Calibrated
    # for the classical embedder on synthetic procedures (seeds 7, 11, 13, 17, GT-derived tracks): the
    # same lesion scored 0.91-0.998, different lesions of one palette colour up to 0.997. Those look-alikes
    # are kept out by the shape agreement, the node veto and the conflict rule rather than by the ramp;
    # 0.96 is the floor with proposal purity 1.0 at every merge threshold down to 0.40 on those four
    # (8 views per track; 0.95 only down to 0.47, 0.94 mixed one at 0.5). Recalibrate with
    # app/evaluation/identity.py on real footage or for another embedder.
    hist_floor: float = 0.96
    hist_ceiling: float = 1.0
    # Views whose mask has fewer pixels than `min_view_pixels` are not compared (a lesion glimpsed at the
    # edge or far away is a few dark pixels that resemble any other), unless a track has no larger view.
    # The histogram term is scaled by min(1, smaller view's pixels / reliable_view_pixels): little
    # evidence may not auto-merge on colour alone.
    min_view_pixels: int = 150
    reliable_view_pixels: int = 300
    # Feature-match verification: RANSAC inliers between the two tracks' views; `match_saturation`
    # inliers count as full verification. Combined with the histogram term as a probabilistic OR,
    # because many geometric inliers are strong evidence while their absence (viewpoint change) is weak.
    match_min_inliers: int = 12
    match_saturation: int = 40
    # Node co-assignment: a node of one track counts if the other track's place has a node within
    # `node_hops` hops, not at all beyond. 1, not the filter's 2: the classical Layer 1 map is coarse
    # (about a dozen nodes per procedure), and 2 hops would cover most of it.
    node_hops: int = 1
    # A node holding fewer than this share of a track's placed frames is not part of its place (a
    # mislocalized frame); see candidates.node_coassignment.
    node_support_share: float = 0.05
    # A track's place is read from the frames where the lesion looks at least this share of its largest
    # apparent size among the frames Layer 1 placed (candidates.near_nodes): Layer 1 places the camera,
    # and a lesion seen from afar for hundreds of frames would otherwise "be" everywhere the camera was
    # on its way. 0 = every frame (the earlier rule). Set on the six realistic-speed development
    # procedures (app.synth seeds 7, 11, 23, 71, 73, 79, the pipeline's own tracks): same-
    # lesion auto-merges at 0.5, purity 1.0 throughout, 36 at 0.5, 38 at 0.7, 36 at 0.8-0.9.
    near_share: float = 0.7
    # Temporal separation: exp(-gap / temporal_scale), gap in registry frames between the two tracks'
    # visible intervals. Short gaps are track fragmentation (the masklet was lost and restarted).
    temporal_scale: float = 150.0
    # Shape: the median mask solidity of the two tracks (app/pipeline/identity/shape.py) must agree for
    # the colour term to count: full within `shape_tolerance`, none beyond `shape_limit`; the histogram
    # term is multiplied by this agreement. Measured on synthetic procedures (seeds 7, 11, 13, 17, 8 views
    # per track): the same lesion differed by <= 0.066, look-alike lesions of one colour by up to 0.24.
    shape_tolerance: float = 0.04
    shape_limit: float = 0.12
    # The solidity difference is first reduced by this many times the sum of the two tracks' own view
    # scatter (median absolute deviation over their whole-outline views, shape.whole_outline_spread):
    # tracker masks regrow ragged after an occlusion, and a difference the masks' own noise explains is
    # no evidence of another outline. GT masks scatter little, so clean tracks keep the plain ramp.
    shape_noise_scale: float = 1.0
    # The shape cue needs at least this many whole-outline views (not cut by the frame edge or scope
    # border, usable size) on each track, else it abstains (no factor): a median of one or two views is
    # not outvoting a fold or a regrown mask, and cut views read convex whatever the lesion. On the six
    # realistic-speed development procedures the cue judged pairs on 0-2 whole views and
    # zeroed the colour of three same-lesion pairs (one stalked polyp's withdrawal track all cut, 0.96,
    # against 0.85 on insertion); 3 gave 47 of 84 same-lesion auto-merges at 0.5 and purity 1.0 down
    # to 0.35, against 44 of 45 (one wrong) with the cut-view fallback (0) and 45 of 46 with 1 or 2.
    shape_min_views: int = 3
    # Node veto: a pair whose node component (when there is one) is below `node_merge_min` is not
    # auto-merged whatever its score, but reviewed: Layer 1 places most of their frames apart.
    node_merge_min: float = 0.5
    # Place agreement for a pair without node evidence (Layer 1 placed one of the tracks nowhere): only
    # a track lost and restarted, visible intervals at most `fragment_gap` registry frames apart (1 s
    # at 25 fps, stride 1), may auto-merge; any other such pair is reviewed (score.place_disagreement). On
    # app.synth seed 11 such pairs of different lesions scored up to 0.61 on colour and a 31-frame gap
    # (the camera had moved 56 mm); the same lesion restarted after 19 frames.
    fragment_gap: int = 25
    # Size veto: two tracks seen from a shared Layer 1 node whose median apparent sizes there (box
    # side, px) differ by more than this factor at every shared node are not auto-merged but reviewed
    # (see candidates.size_ratio). Measured with GT boxes on app.synth seeds 7-47: same-lesion pairs
    # <= 2.49 on the coarser Layer 1 map (a shared node only where the camera came closest, where size
    # changes fastest with distance) and <= 1.68 on the denser one, 3.03 once on a degraded render (a
    # 3-frame track, score 0.41); different lesions it sends to review 3.6-5.3 (seed 41: two pale
    # sessile polyps 78 mm apart within one node, 5.3).
    size_ratio_max: float = 3.0
    # Ambiguity: an auto-merge a-b whose rival pairing (b with a's co-visible neighbour, or a with b's)
    # is also an auto-merge proposal within this margin of its score goes to review, and so does the
    # rival (score.resolve_conflicts). On the clean app.synth procedures the right pairing of such
    # neighbours led its rival by 0.074 or more; on a degraded one the wrong pairing led by 0.028.
    ambiguity_margin: float = 0.05
    # Cannot-link: two tracks co-visible with boxes overlapping at least this much (IoU) in every shared
    # frame follow one lesion (two prompts on it whose tracks run into each other), not two; app.synth
    # seed 101 had such a pair. Neighbouring lesions' boxes touch, they do not overlap by half.
    same_object_iou: float = 0.5

    def __post_init__(self) -> None:
        if self.reject_threshold > self.merge_threshold:
            raise ValueError(f"reject_threshold ({self.reject_threshold}) must not exceed the merge threshold "
                             f"(merge_threshold, {self.merge_threshold})")
        if min(self.weight_appearance, self.weight_node, self.weight_temporal) < 0:
            raise ValueError("identity weights must be non-negative")
        if self.hist_ceiling <= self.hist_floor:
            raise ValueError("hist_ceiling must exceed hist_floor")
        if self.shape_limit <= self.shape_tolerance:
            raise ValueError("shape_limit must exceed shape_tolerance")
        if self.shape_noise_scale < 0:
            raise ValueError("shape_noise_scale must be non-negative")
        if self.shape_min_views < 0:
            raise ValueError("shape_min_views must be non-negative")
        if self.size_ratio_max < 1:
            raise ValueError("size_ratio_max is a ratio of the larger to the smaller size: at least 1")
        if not 0 <= self.near_share <= 1:
            raise ValueError("near_share must lie in [0, 1]")
        if not 0 <= self.node_support_share < 1:
            raise ValueError("node_support_share must lie in [0, 1)")
        if self.ambiguity_margin < 0:
            raise ValueError("ambiguity_margin must be non-negative")
        if not 0 < self.same_object_iou <= 1:
            raise ValueError("same_object_iou must lie in (0, 1]")
        if self.fragment_gap < 0:
            raise ValueError("fragment_gap must be non-negative")

    @classmethod
    def from_settings(cls, settings: Any, **overrides: Any) -> IdentityParams:
        """The params a deployment set: each `identity_<name>` setting (env LESIONMAP_IDENTITY_<NAME>,
        app/core/config.py) is this class's field `<name>`, taking its default from here; the fields
        no setting names keep their calibrated defaults. A setting this class lacks is a TypeError."""
        values = {name.removeprefix(SETTING_PREFIX): value for name, value in vars(settings).items()
                  if name.startswith(SETTING_PREFIX)}
        return cls(**{**values, **overrides})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> IdentityParams:
        """The params a run recorded (`to_dict`); keys this version does not know are ignored, and
        constants a run recorded before they existed keep their defaults."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})


@dataclass(frozen=True)
class TrackView:
    """One frame of a track as the identity stage sees it: an RGB crop around the lesion and its mask."""

    frame: int  # video frame index
    crop: np.ndarray  # RGB uint8 (h, w, 3)
    mask: np.ndarray  # bool (h, w): the lesion inside the crop
    role: str = "representative"  # first | representative | last | other
    # The lesion's outline is cut by the frame edge or the scope's black border (views.outline_cut): its
    # solidity is that of the cut, not of the lesion, so the shape cue skips such a view when it can.
    cut: bool = False


@dataclass
class TrackInput:
    """What Layers 1 and 2 hand over for one track.

    `frames` are the tracked video frames (sorted), `outside[i]` says the target was not visible in
    frames[i]; `nodes[i]` is Layer 1's node for frames[i] (-1 = not localized). `views` holds the
    crops (representative first is customary, any order works)."""

    track_id: int
    frames: np.ndarray
    outside: np.ndarray
    views: list[TrackView]
    nodes: np.ndarray | None = None
    boxes: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames, dtype=np.int64)
        self.outside = np.asarray(self.outside, dtype=bool)
        if self.frames.shape != self.outside.shape:
            raise ValueError(f"track {self.track_id}: frames and outside differ in length")
        if self.nodes is not None:
            self.nodes = np.asarray(self.nodes, dtype=np.int64)
            if self.nodes.shape != self.frames.shape:
                raise ValueError(f"track {self.track_id}: nodes and frames differ in length")
        if self.boxes is not None:
            self.boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
            if self.boxes.shape[0] != self.frames.shape[0]:
                raise ValueError(f"track {self.track_id}: boxes and frames differ in length")
        if not self.views:
            raise ValueError(f"track {self.track_id}: at least one view (crop + mask) is needed")

    @property
    def visible_frames(self) -> np.ndarray:
        return self.frames[~self.outside]

    @property
    def node_set(self) -> np.ndarray:
        """Distinct nodes of the visible frames that Layer 1 placed (sorted)."""
        if self.nodes is None:
            return np.zeros(0, dtype=np.int64)
        placed = self.nodes[~self.outside]
        return np.unique(placed[placed >= 0])

    def representative_view(self) -> TrackView:
        for view in self.views:
            if view.role == "representative":
                return view
        return self.views[0]


@dataclass
class PairScore:
    """One candidate pair. `components` holds appearance / node / temporal (None = no evidence) and the
    raw terms behind them; `reason` says in words why the proposal is what it is."""

    a: int
    b: int
    score: float
    components: dict[str, float | None]
    proposal: str
    reason: str
    cannot_link_frame: int | None = None
    gap_registry: int = 0
    gap_frames: int = 0
    gap_seconds: float | None = None
    shared_nodes: list[int] = field(default_factory=list)
    views: tuple[int, int] | None = None  # video frames of the best-matching views (a's, b's)

    @property
    def key(self) -> tuple[int, int]:
        return (self.a, self.b)

    def to_dict(self) -> dict[str, Any]:
        return {
            "a": self.a,
            "b": self.b,
            "score": round(float(self.score), 6),
            "components": {k: (None if v is None else round(float(v), 6)) for k, v in self.components.items()},
            "proposal": self.proposal,
            "reason": self.reason,
            "cannot_link_frame": self.cannot_link_frame,
            "gap_registry": self.gap_registry,
            "gap_frames": self.gap_frames,
            "gap_seconds": self.gap_seconds,
            "shared_nodes": list(self.shared_nodes),
            "views": list(self.views) if self.views else None,
        }


def pair_key(a: int, b: int) -> tuple[int, int]:
    if a == b:
        raise ValueError(f"a pair needs two different tracks, got {a} twice")
    return (a, b) if a < b else (b, a)
