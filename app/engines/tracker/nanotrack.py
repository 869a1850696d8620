"""Layer 2's default engine: the NanoTrack v2 Siamese tracker (shipped, see nanotrack_files.py),
held to account by optical flow and by its own backbone's view of the prompt, so that a track ends,
or marks frames lost, when the lesion is gone instead of reporting a box on other tissue.

NanoTrack re-centres on a lesion through large motion and blur better than flow or OpenCV's stock
trackers, but it always answers: when the lesion leaves the view it settles on other tissue with its
score still high, and its box grows slowly, so it lags a lesion the scope approaches. Per frame:

- the flow (features inside the box followed forward and back, a similarity transform fitted to them)
  agreeing with NanoTrack (IoU >= agree_iou) gives the box its size and pulls its centre; NanoTrack
  is re-templated there when its own size has fallen behind;
- the lesion is leaving the view when the followed tissue leaves the frame or the scope's field of
  view, when the box lies mostly outside the view, or when it sits at an edge it has been moving
  toward (only where the flow followed the tissue, and not for a lesion filling the view);
- the box's similarity to the prompt (cosine of NanoTrack's backbone features of the box centre,
  nanotrack_look.py) is the frame's confidence; at an edge, a box that fades (its similarity falls
  well under its running level, or its colour is unlike the prompt's) has lost a lesion sliding out.
  Under min_similarity the lesion is searched for by that look around the box (Look.search, every
  place of NanoTrack's search window at three sizes); a place at least search_accept like the prompt
  stands, and NanoTrack is restarted on it.

A frame out of view or under min_similarity is lost: no box is claimed for it (`missing`). Up to
`patience - 1` lost frames in a row are bridged, and the track goes on once the lesion is found again
with strong evidence: reacquire_similarity for confirm_frames frames in a row, or after an exit the
higher reacquire_after_exit and not at the edge the lesion left by. Otherwise the track ends at the
first lost frame."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from app.engines.tracker.classical import ClassicalParams, ClassicalTracker
from app.engines.tracker.common import Box, StreamingTracker, box_iou, clip_box
from app.engines.tracker.nanotrack_files import SHIPPED_DIR, ModelFileError, create_tracker, verified_files
from app.engines.tracker.nanotrack_look import Look, centre
from app.values import MaskletFrame


@dataclass(frozen=True)
class NanoParams:
    work_width: int = 480
    max_corners: int = 60  # features followed inside the box per frame
    corner_quality: float = 0.01
    lk_window: int = 21
    lk_fb_px: float = 1.0  # a feature whose forward-backward round trip misses by more is dropped
    min_flow_points: int = 6  # fewer consistent features: the flow has no answer this frame
    min_inlier_share: float = 0.5  # of the consistent features, inliers of the fitted similarity
    max_scale_step: float = 1.25  # the flow's change of scale in one frame is clipped to this factor
    # ... and the place found stands if it is this like the prompt: a search finds the best place
    # wherever it looks, so it needs more than a box that was followed (the best place in frames without
    # the lesion: median 0.53, 90th percentile 0.58, on the KUMC clip)
    search_accept: float = 0.6
    agree_iou: float = 0.3
    flow_pull: float = 0.5  # where both agree, the centre is this share of the way to the flow's
    retemplate_ratio: float = 1.2  # NanoTrack's box size this far from the fused one: re-template it ...
    retemplate_similarity: float = 0.6  # ... if the box is this like the prompt
    out_of_view_share: float = 0.6  # share of followed features leaving the frame or field of view
    fov_min_share: float = 0.5  # the box needs this share inside the field of view
    edge_px: float = 2.0  # a box this close to the frame's edge or the scope's surround touches it
    exit_speed: float = 0.02  # ... and leaves through it when moving toward it this fast (share of width per frame)
    exit_max_share: float = 0.5  # ... unless the box spans more than this share of the view
    velocity_update: float = 0.5  # running box velocity = (1 - u) * velocity + u * this frame's motion
    # Cosine similarity of the box's backbone features to the prompt's (nanotrack_look.py). Measured on
    # NanoTrack alone's boxes on both real development sets: 0.5 keeps 73 % / 100 % of the boxes on the
    # lesion (CVC / KUMC) and 18 % / 4 % of those off it; 0.4 keeps 95 % / 100 % and 55 % / 36 %.
    min_similarity: float = 0.35
    # At an edge, a box whose similarity fell under edge_drop x its running level, or whose colour
    # likeness to the prompt's mask (the classical engine's H-S histogram) is under min_colour, has
    # lost a lesion that slid out (min_colour: 5 % of boxes on the lesion in CVC-ClinicDB are under it)
    min_colour: float = 0.35
    edge_drop: float = 0.6
    level_update: float = 0.3
    reacquire_similarity: float = 0.45  # after lost frames, this like the prompt for confirm_frames in a row ...
    reacquire_after_exit: float = 0.6  # ... and this after the lesion left the view (as search_accept)
    confirm_frames: int = 2
    # lost frames bridged (a fifth of a second at 25 fps): blur, fluid, a fold. Longer gaps end the track,
    # and a lesion seen again after one is a new track (identity joins them, Layer 4): a track bridging
    # it would overlap a second prompt's track of the same lesion, which identity can never merge
    patience: int = 6
    min_prompt_px: int = 25


class NanoTracker(StreamingTracker):
    name = "nanotrack"
    version = "1"

    def __init__(self, params: NanoParams | None = None, model_dir: Path | None = None, **_: object):
        self.params = params or NanoParams()
        self.work_width = self.params.work_width
        self.model_dir = Path(model_dir) if model_dir else SHIPPED_DIR
        verified_files(self.model_dir)  # a missing or damaged file says so now, not on the first track
        self._look = Look(self.model_dir)
        # The prompt's mask (GrabCut in the box) and the scope's black surround come from the classical
        # engine's pieces.
        self._pieces = ClassicalTracker(ClassicalParams(work_width=self.params.work_width))

    @classmethod
    def is_available(cls) -> tuple[bool, str]:
        if not hasattr(cv2, "TrackerNano"):
            return False, f"OpenCV {cv2.__version__} has no TrackerNano"
        try:
            verified_files(SHIPPED_DIR)
        except ModelFileError as exc:
            return False, str(exc)
        return True, "ok"

    def info(self) -> dict:
        return {"name": self.name, "version": self.version, "params": asdict(self.params),
                "model": "NanoTrack v2 (Apache-2.0)"}

    def propagate_iter(self, frames: Iterable[np.ndarray], prompt_box: Box,
                       direction: str) -> Iterator[MaskletFrame]:
        p = self.params
        pieces = self._pieces
        it = iter(frames)
        first = next(it, None)
        if first is None:
            return
        h, w = first.shape[:2]
        box = clip_box(tuple(float(v) for v in prompt_box), w, h)
        if box[2] - box[0] < 2 or box[3] - box[1] < 2:
            yield MaskletFrame(box, None, 0.0, lost=True, reason="empty_box")
            return
        gray = cv2.cvtColor(first, cv2.COLOR_RGB2GRAY)
        hsv = cv2.cvtColor(first, cv2.COLOR_RGB2HSV)
        mask = pieces.prompt_mask(first, hsv, box)
        yield MaskletFrame(box, mask, 1.0)
        if (box[2] - box[0]) * (box[3] - box[1]) < p.min_prompt_px:
            if next(it, None) is not None:
                yield MaskletFrame(box, None, 0.0, True, "too_small")
            return

        bgr = cv2.cvtColor(first, cv2.COLOR_RGB2BGR)
        prompt_look = self._look.embed(bgr, box)
        prompt_colour = pieces._hist(hsv, mask)
        nano = create_tracker(self.model_dir)
        nano.init(bgr, _xywh(box))
        template_size = _size(box)
        prev_gray, prev_box, prev_mask = gray, box, mask
        mask_at = box  # the box prev_mask was made in (prev_box follows the prediction through lost frames)
        uncertain: list[MaskletFrame] = []  # bridged frames, reported once the lesion is found again
        first_reason = None
        confirmed = 0
        velocity = np.zeros(2)
        level = None  # running similarity of the frames followed
        for rgb in it:
            bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            pieces._surround &= gray < pieces.params.surround_value
            ok, xywh = nano.update(bgr)
            nano_box = clip_box(_box(xywh), w, h) if ok else None
            flow_box, left = self._flow(prev_gray, gray, prev_box, w, h)
            prev_gray = gray
            cand, agree = self._fuse(nano_box, flow_box)
            reason, similarity = None, 0.0
            if cand is None:
                cand, reason = prev_box, "no_answer"
            elif left >= p.out_of_view_share or self._fov_share(cand, w, h) < p.fov_min_share:
                reason = "out_of_view"
            # leaving is judged only where the flow followed the tissue: between frames far apart (a
            # jump the flow cannot follow) the box's velocity says nothing about where the lesion went
            elif flow_box is not None and self._leaving(cand, velocity, w, h):
                reason = "out_of_view"
            elif first_reason == "out_of_view" and self._edges(cand, w, h).any():
                reason = "out_of_view"  # what sits at the edge the lesion left by is not the lesion coming back
            else:
                similarity = self._similar(bgr, cand, prompt_look)
                if similarity < p.min_similarity:
                    # the box does not look like the lesion: look for the lesion around it by its look
                    found, where = self._look.search(bgr, prompt_look, cand)
                    if found >= p.search_accept and not (first_reason == "out_of_view" and self._edges(where, w, h).any()):
                        cand, agree, similarity = clip_box(where, w, h), False, found
                unlike = similarity < p.min_similarity
                if self._at_edge(cand, w, h) and (unlike or (level is not None and similarity < p.edge_drop * level)
                                                  or self._colour(rgb, cand, prompt_colour) < p.min_colour):
                    # a lesion sliding out through an edge fades from its box as it goes (in look or in
                    # colour), while the tracker stays on the tissue along the edge: it has left the view
                    reason = "out_of_view"
                elif unlike:
                    reason = "appearance"
            if reason is None and uncertain:
                # found again: after an exit the lesion is known to have gone, so it needs more
                need = p.reacquire_after_exit if first_reason == "out_of_view" else p.reacquire_similarity
                strong = similarity >= need
                confirmed = confirmed + 1 if strong else 0
                if not strong or confirmed < p.confirm_frames:
                    reason = first_reason
            if reason is not None:
                if not uncertain:
                    first_reason, confirmed = reason, 0
                uncertain.append(MaskletFrame(cand, None, 0.0, reason=reason, missing=True))
                if len(uncertain) >= p.patience:
                    yield MaskletFrame(uncertain[0].box, None, 0.0, True, first_reason)
                    return
                prev_box = cand  # follow the prediction through the bridged frame, without learning
                continue
            if uncertain:
                # the confirming frames were the lesion after all; the ones before them stay lost
                held = uncertain[len(uncertain) - (confirmed - 1):] if confirmed > 1 else []
                yield from uncertain[:len(uncertain) - len(held)]
                for f in held:
                    yield MaskletFrame(f.box, _box_mask(prev_mask, mask_at, f.box), similarity)
                uncertain, confirmed, first_reason = [], 0, None
            mask = self._segment(rgb, _box_mask(prev_mask, mask_at, cand), cand)
            retemplate = agree and similarity >= p.retemplate_similarity and not (
                1 / p.retemplate_ratio <= _size(cand) / template_size <= p.retemplate_ratio)
            if retemplate or (not agree and nano_box is not None and box_iou(cand, nano_box) < p.agree_iou):
                # NanoTrack's own size lags a lesion the scope approaches; where the search found the
                # lesion away from NanoTrack's box, NanoTrack is restarted there
                nano.init(bgr, _xywh(cand))
                template_size = _size(cand)
            yield MaskletFrame(cand, mask, float(np.clip(similarity, 0.0, 1.0)))
            velocity = (1 - p.velocity_update) * velocity + p.velocity_update * (np.array(centre(cand)) - centre(prev_box))
            level = similarity if level is None else (1 - p.level_update) * level + p.level_update * similarity
            prev_box, prev_mask, mask_at = cand, mask, cand
        # the frames ran out while the lesion was uncertain: nothing was found, the track ends there
        if uncertain:
            yield MaskletFrame(uncertain[0].box, None, 0.0, True, first_reason)

    # ---- pieces ----------------------------------------------------------------------------------

    def _flow(self, prev_gray: np.ndarray, gray: np.ndarray, box: Box, w: int, h: int) -> tuple[Box | None, float]:
        """(the box moved by the similarity that the tissue inside it followed, or None without a
        consistent answer; the share of followed features that left the frame or field of view)."""
        p = self.params
        x0, y0, x1, y1 = (int(round(v)) for v in clip_box(box, w, h))
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None, 0.0
        roi = np.zeros_like(prev_gray)
        roi[y0:y1, x0:x1] = 255
        if self._pieces._surround.any():
            roi[self._pieces._surround] = 0
        pts = cv2.goodFeaturesToTrack(prev_gray, p.max_corners, p.corner_quality, 3, mask=roi)
        if pts is None or len(pts) < p.min_flow_points:
            return None, 0.0
        lk = dict(winSize=(p.lk_window, p.lk_window), maxLevel=3,
                  criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, pts, None, **lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, nxt, None, **lk)
        good = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - pts, axis=2)[:, 0] < p.lk_fb_px)
        if good.sum() < p.min_flow_points:
            return None, 0.0
        a, b = pts[good, 0], nxt[good, 0]
        left = float(np.mean(~self._in_view(b, w, h)))
        matrix, inliers = cv2.estimateAffinePartial2D(a, b, method=cv2.RANSAC, ransacReprojThreshold=2.0)
        if matrix is None or inliers is None or inliers.mean() < p.min_inlier_share:
            return None, left
        scale = float(np.clip(np.hypot(matrix[0, 0], matrix[1, 0]), 1 / p.max_scale_step, p.max_scale_step))
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        ncx, ncy = matrix @ np.array([cx, cy, 1.0])
        hw, hh = (box[2] - box[0]) / 2 * scale, (box[3] - box[1]) / 2 * scale
        return (ncx - hw, ncy - hh, ncx + hw, ncy + hh), left

    def _in_view(self, pts: np.ndarray, w: int, h: int) -> np.ndarray:
        inside = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
        surround = self._pieces._surround
        if surround.any():
            xi = np.clip(pts[:, 0].astype(int), 0, w - 1)
            yi = np.clip(pts[:, 1].astype(int), 0, h - 1)
            inside &= ~surround[yi, xi]
        return inside

    def _edges(self, box: Box, w: int, h: int) -> np.ndarray:
        """Which of the frame's edges (left, top, right, bottom) the box touches, the scope's black
        surround counting as the edge it borders."""
        m = self.params.edge_px
        touch = np.array([box[0] <= m, box[1] <= m, box[2] >= w - m, box[3] >= h - m])
        surround = self._pieces._surround
        if surround.any() and not touch.any():
            x0, y0, x1, y1 = (int(round(v)) for v in clip_box(box, w, h))
            k = int(m) + 2
            for i, sl in enumerate(((slice(y0, y1), slice(max(0, x0 - k), x0 + 1)),
                                      (slice(max(0, y0 - k), y0 + 1), slice(x0, x1)),
                                      (slice(y0, y1), slice(x1 - 1, min(w, x1 + k))),
                                      (slice(y1 - 1, min(h, y1 + k)), slice(x0, x1)))):
                touch[i] = bool(surround[sl].any())
        return touch

    def _exit_edges(self, box: Box, w: int, h: int) -> np.ndarray:
        """The edges a lesion in this box could be leaving by: the ones it touches, unless it fills the
        view (a lesion that large touches the view's edges whichever way the scope moves)."""
        if box[2] - box[0] > self.params.exit_max_share * w or box[3] - box[1] > self.params.exit_max_share * h:
            return np.zeros(4, bool)
        return self._edges(box, w, h)

    def _at_edge(self, box: Box, w: int, h: int) -> bool:
        return bool(self._exit_edges(box, w, h).any())

    def _leaving(self, box: Box, velocity: np.ndarray, w: int, h: int) -> bool:
        """The box sits at an edge and has been moving toward it: the lesion is leaving the view (a
        tracker that lost it there settles on the tissue along the edge, its score still high)."""
        speed = self.params.exit_speed * w
        toward = np.array([-velocity[0], -velocity[1], velocity[0], velocity[1]]) > speed
        return bool((self._exit_edges(box, w, h) & toward).any())

    def _fov_share(self, box: Box, w: int, h: int) -> float:
        """Share of the box inside the frame and outside the scope's black surround."""
        area = max(1.0, (box[2] - box[0]) * (box[3] - box[1]))
        x0, y0, x1, y1 = (int(round(v)) for v in clip_box(box, w, h))
        if x1 <= x0 or y1 <= y0:
            return 0.0
        inside = float((x1 - x0) * (y1 - y0))
        surround = self._pieces._surround
        if surround.any():
            inside -= float(surround[y0:y1, x0:x1].sum())
        return inside / area

    def _fuse(self, nano_box: Box | None, flow_box: Box | None) -> tuple[Box | None, bool]:
        """(the frame's box, whether NanoTrack and the flow agreed on it). Where the flow agrees with
        NanoTrack, it gives the box's size (NanoTrack's lags a lesion the scope approaches) and pulls
        its centre; elsewhere NanoTrack's box stands."""
        p = self.params
        agree = nano_box is not None and flow_box is not None and box_iou(nano_box, flow_box) >= p.agree_iou
        if not agree:
            return nano_box, agree
        ncx, ncy = centre(nano_box)
        fcx, fcy = centre(flow_box)
        cx, cy = ncx + p.flow_pull * (fcx - ncx), ncy + p.flow_pull * (fcy - ncy)
        hw, hh = (flow_box[2] - flow_box[0]) / 2, (flow_box[3] - flow_box[1]) / 2
        return (cx - hw, cy - hh, cx + hw, cy + hh), True

    def _segment(self, rgb: np.ndarray, carried: np.ndarray, box: Box) -> np.ndarray:
        """The lesion's mask in this frame: GrabCut seeded by the mask carried from the last frame (the
        classical engine's re-segmentation), kept inside the box; the carried mask where GrabCut finds
        nothing of a sensible size. Layer 4 compares lesions by their masked views, and Layer 3 keeps
        the mask's points: a mask only moved with the box drifts off the lesion's outline."""
        pieces = self._pieces
        refined = pieces._refine(rgb, carried)
        h, w = carried.shape
        x0, y0, x1, y1 = (int(round(v)) for v in clip_box(box, w, h))
        inside = np.zeros_like(refined)
        inside[y0:y1, x0:x1] = True
        refined &= inside
        area, carried_area = float(refined.sum()), float(carried.sum())
        ok = pieces.params.refine_min_ratio * carried_area <= area <= pieces.params.refine_max_ratio * carried_area
        return refined if ok and area >= pieces.params.min_area_px else carried

    def _colour(self, rgb: np.ndarray, box: Box, prompt_colour: np.ndarray) -> float:
        """The classical engine's colour likeness (H-S histogram, saturation relative to the view) of
        the ellipse inscribed in the box to the prompt's mask."""
        h, w = rgb.shape[:2]
        box = clip_box(box, w, h)
        if box[2] - box[0] < 2 or box[3] - box[1] < 2:
            return 0.0
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        return self._pieces._appearance(prompt_colour, self._pieces._hist(hsv, self._pieces._ellipse(box, h, w)))

    def _similar(self, bgr: np.ndarray, box: Box, prompt_look: np.ndarray) -> float:
        if box[2] - box[0] < 2 or box[3] - box[1] < 2:
            return 0.0
        return self._look.similarity(prompt_look, self._look.embed(bgr, box))


def _box_mask(prev_mask: np.ndarray, prev_box: Box, box: Box) -> np.ndarray:
    """The previous mask carried from its box onto the new one (shift and scale), kept inside it."""
    h, w = prev_mask.shape
    sx = (box[2] - box[0]) / max(1e-3, prev_box[2] - prev_box[0])
    sy = (box[3] - box[1]) / max(1e-3, prev_box[3] - prev_box[1])
    m = np.float32([[sx, 0, box[0] - sx * prev_box[0]], [0, sy, box[1] - sy * prev_box[1]]])
    out = cv2.warpAffine(prev_mask.astype(np.uint8), m, (w, h), flags=cv2.INTER_NEAREST) > 0
    x0, y0, x1, y1 = (int(round(v)) for v in clip_box(box, w, h))
    keep = np.zeros_like(out)
    keep[y0:y1, x0:x1] = True
    out &= keep
    if out.sum() < 4:
        out = ClassicalTracker._ellipse(box, h, w)
    return out


def _xywh(box: Box) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = box
    return (int(round(x0)), int(round(y0)), max(1, int(round(x1 - x0))), max(1, int(round(y1 - y0))))


def _box(xywh) -> Box:
    x, y, bw, bh = xywh
    return (float(x), float(y), float(x + bw), float(y + bh))


def _size(box: Box) -> float:
    return float(np.sqrt(max(1.0, (box[2] - box[0]) * (box[3] - box[1]))))
