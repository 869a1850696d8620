"""A lesion tracker that needs no weights: GrabCut mask from the box, DIS optical flow to carry the mask
and the box to the next frame, GrabCut re-segmentation seeded by the warped mask, a stock box tracker
to re-acquire the lesion where the flow loses it, and guards that end the masklet instead of letting it
slide onto the colon wall.

Flow guards, each a recorded constant (ClassicalParams):
- out of view: most of the mask flows out of the frame, or the visible mask shrinks far below the
  largest it has been while touching the border (judged by patience, as the losses below are);
- occluded / lost: forward-backward flow consistency over the mask collapses, or the colour histogram
  of the mask no longer resembles the lesion's (running) reference;
- washed out: specular / saturated pixels suddenly fill the view (water jet, light flare);
- too small: the mask falls below min_area_px, or the prompt box itself is under min_prompt_px;
- warp collapsed: the carried mask shrinks to a fraction of the last one away from the border (a
  smeared frame), and the previous mask is carried on by the median motion instead.

A failed flow check is one signal, not the end. Where the flow loses the lesion (collapsed, inconsistent,
appearance, out of view) or carries it further than video moves in a frame, a stock box tracker (CSRT,
see proposer.py), started on the last frame that was followed, proposes a box; it stands if the lesion's
appearance is found in it and, for an out-of-view loss, if it is not stuck at the edge where the lesion
left. A re-acquisition is held back until the flow carries on from it for confirm_frames frames looking
as the lesion did before it was lost; the flow carrying something else from there, or the proposer
carrying alone for max_held frames, ends the track where the lesion was lost. A frame that neither the
flow nor the proposer can follow is tolerated `patience - 1` times in a row (blur, a fold, a burst of
fluid); on the patience-th such frame the first failing frame is reported lost and the masklet ends.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from app.engines.tracker.common import Box, StreamingTracker, box_iou, clip_box, mask_box
from app.engines.tracker.proposer import BoxProposer, resolve
from app.values import MaskletFrame

# Flow failures after which the lesion may still be in view; the others end the masklet at once.
REACQUIRABLE = ("warp_collapsed", "flow_inconsistent", "appearance", "out_of_view")


@dataclass(frozen=True)
class ClassicalParams:
    work_width: int = 320
    context: float = 0.6  # crop margin around the box, as a fraction of its size (min context_px)
    context_px: int = 48
    grabcut_iters_init: int = 4
    grabcut_iters_step: int = 2
    init_min_fill: float = 0.15  # GrabCut mask below this share of the box -> inscribed ellipse instead
    init_max_fill: float = 0.97
    refine_max_ratio: float = 1.25  # refined/warped area outside [min, max] -> keep the warped mask
    refine_min_ratio: float = 0.8
    refine_lesion_px: float = 48.0  # re-segmentation of a larger lesion runs shrunk to this size
    refine_grow: float = 0.04  # re-segmentation may add at most this share of the mask size around it
    dark_value: int = 40  # V below this (0-255) is lumen or the scope's black surround, never lesion ...
    dark_relative: float = 0.5  # ... nor below this share of the 75th percentile of V in the prompt box
    surround_value: int = 15  # grey below this, touching the image edge in every frame: outside the optics
    box_mask_weight: float = 0.8  # box = w * (mask box + prompt padding) + (1 - w) * flow-moved box
    min_area_px: int = 16  # a lesion far down the lumen is followed down to about 4 x 4 working pixels ...
    min_prompt_px: int = 25  # ... but a prompt box smaller than this (pixels) is not propagated at all
    warp_fb_px: float = 2.0  # a warped pixel whose flow round trip misses by more (or fb_tolerance_rel) is dropped
    warp_collapse: float = 0.5  # warped area below this share of the previous mask, not at the border
    out_of_view_flow_share: float = 0.6  # share of mask pixels whose flow leaves the frame
    out_of_view_shrink: float = 0.2  # visible area / largest area, when touching the border
    fb_tolerance_px: float = 2.0
    fb_tolerance_rel: float = 0.15  # fast motion: tolerate this share of the displacement
    min_fb_consistency: float = 0.35
    texture_min_gradient: float = 24.0  # Sobel magnitude (gray 0-255) for a pixel to count in the FB check
    min_textured_share: float = 0.05  # fewer textured pixels than this share: no FB evidence either way
    min_appearance: float = 0.35  # 1 - Bhattacharyya distance of H-S histograms to the reference
    reference_update: float = 0.15  # running reference = (1 - u) * ref + u * current on good frames
    washed_fraction: float = 0.4  # washed out: specular share of the whole view above this ...
    washed_jump: float = 0.25  # ... and this far above its running level (a flare, not a slow approach)
    specular_update: float = 0.2
    specular_value: float = 0.92
    specular_saturation: float = 0.25
    patience: int = 4  # failing frames in a row that end the track: a fold or a burst of fluid is bridged
    rng_seed: int = 0  # GrabCut's k-means draws from OpenCV's global RNG: seeded so a rerun is identical
    dis_preset: int = cv2.DISOPTICAL_FLOW_PRESET_MEDIUM
    hist_sat_centre: float = 96.0  # the view's median saturation maps here in the appearance histogram
    proposer: str = "csrt"  # stock box tracker asked where the flow fails (mil where CSRT is missing)
    min_reacquire_appearance: float = 0.35  # its box is the lesion's if the appearance is this close
    reacquired_score: float = 0.5  # a re-acquired frame's score is this share of its appearance
    proposal_agree_iou: float = 0.3  # flow box and proposal overlapping this much are one answer
    switch_margin: float = 0.05  # a proposal replaces a carried mask only if it looks this much more alike
    jump_share: float = 0.35  # a box centre moving more than this share of the box size in one frame ...
    jump_scale: float = 1.3  # ... or its size changing more than this factor: ask the proposer too
    confirm_frames: int = 3  # frames the flow must carry on from a re-acquisition before it stands ...
    confirm_appearance: float = 0.5  # ... each this close to the lesion's look before it was lost
    max_held: int = 50  # a re-acquisition the flow has not confirmed over this many frames ends the track
    proposer_hold: int = 12  # frames of agreement after which the proposer is stopped (it costs time)
    # failures that end a track on their first frame; the others are judged by patience. Out of view is
    # not among them: a lesion at the edge slides out and back as the scope turns, and the flow reads a
    # large lesion crossing the view's octagon as leaving it
    end_at_once: tuple = ("too_small", "not_reacquired")


class ClassicalTracker(StreamingTracker):
    name = "classical"
    version = "4"

    def __init__(self, params: ClassicalParams | None = None, **_: object):
        self.params = params or ClassicalParams()
        self.work_width = self.params.work_width

    def info(self) -> dict:
        return {"name": self.name, "version": self.version, "params": asdict(self.params),
                "proposer": resolve(self.params.proposer)}

    # ---- the propagation loop --------------------------------------------------------------------

    def propagate_iter(self, frames: Iterable[np.ndarray], prompt_box: Box,
                       direction: str) -> Iterator[MaskletFrame]:
        p = self.params
        it = iter(frames)
        first = next(it, None)
        if first is None:
            return
        h, w = first.shape[:2]
        box = clip_box(tuple(float(v) for v in prompt_box), w, h)
        if box[2] - box[0] < 2 or box[3] - box[1] < 2:
            yield MaskletFrame(box, None, 0.0, lost=True, reason="empty_box")
            return
        hsv = cv2.cvtColor(first, cv2.COLOR_RGB2HSV)
        mask = self.prompt_mask(first, hsv, box)
        mbox = mask_box(mask) or box
        # How far the operator's box reaches past the mask's own box, relative to its size: the
        # output box keeps that margin so it stays comparable to the operator's drawing.
        mw, mh = max(1.0, mbox[2] - mbox[0]), max(1.0, mbox[3] - mbox[1])
        pad = ((mbox[0] - box[0]) / mw, (mbox[1] - box[1]) / mh, (box[2] - mbox[2]) / mw, (box[3] - mbox[3]) / mh)
        reference = self._hist(hsv, mask)
        self._specular = self._washed(hsv)
        max_area = float(mask.sum())
        yield MaskletFrame(box, mask, 1.0)
        if (box[2] - box[0]) * (box[3] - box[1]) < p.min_prompt_px:
            # a few pixels far down the lumen carry no outline or texture to follow: the prompt frame
            # is recorded, and the next frame ends the masklet before it wanders onto the wall
            if next(it, None) is not None:
                yield MaskletFrame(box, None, 0.0, True, "too_small")
            return

        dis = cv2.DISOpticalFlow.create(p.dis_preset)
        prev_gray = cv2.cvtColor(first, cv2.COLOR_RGB2GRAY)
        prev_rgb, prev_mask, prev_box = first, mask, box
        self._proposer, self._quiet = None, 0
        failed: list[MaskletFrame] = []  # failing frames, tolerated up to `patience`
        held: list[MaskletFrame] = []  # frames since a re-acquisition, until later frames confirm it
        anchor = reference  # the lesion's look before the last re-acquisition
        confirmed = 0
        for rgb in it:
            gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
            self._surround &= gray < p.surround_value
            step = self._step(dis, prev_gray, gray, rgb, hsv, prev_mask, prev_box, reference, max_area, pad)
            result, new_mask, new_box, hist = self._second_opinion(step, rgb, hsv, prev_rgb, prev_box, reference)
            reacquired = result is not step[0]
            prev_gray = gray
            if not result.lost and held and not reacquired:
                # a re-acquisition stands once the flow carries the lesion on from it, looking as it did
                # before it was lost; the flow carrying something else from there refutes it
                if self._appearance(anchor, hist) < p.confirm_appearance:
                    result = MaskletFrame(result.box, None, 0.0, True, "not_reacquired")
                else:
                    confirmed += 1
            if result.lost:
                failed.append(result)
                if len(failed) >= p.patience or result.reason in p.end_at_once:
                    # an unconfirmed re-acquisition ends with the track: it ends where the lesion was lost
                    end = held[0] if held else failed[0]
                    yield MaskletFrame(end.box, None, 0.0, True, failed[0].reason)
                    return
                # carry the prediction through the tolerated frame, without learning from it
                if new_mask is not None and new_mask.sum() >= p.min_area_px:
                    prev_mask, prev_box = new_mask, new_box
                continue
            # recovered: the tolerated frames were part of the track after all
            out = [MaskletFrame(f.box, f.mask, f.score) for f in failed] + [result]
            failed = []
            if reacquired and not held:
                anchor, confirmed = reference, 0
            if reacquired or held:
                held += out
                if confirmed >= p.confirm_frames:
                    yield from held
                    held = []
                elif len(held) > p.max_held:
                    # the proposer alone has carried the track for too long: a stock tracker that has
                    # lost its target does not say so, it sits on the wall
                    yield MaskletFrame(held[0].box, None, 0.0, True, "not_reacquired")
                    return
            else:
                yield from out
            prev_rgb, prev_mask, prev_box = rgb, new_mask, new_box
            max_area = max(max_area, float(new_mask.sum()))
            if not reacquired and not held:  # only a confirmed track teaches the lesion's look
                reference = (1 - p.reference_update) * reference + p.reference_update * hist
                self._specular += p.specular_update * (self._washed(hsv) - self._specular)
                self._dark = min(float(p.dark_value),
                                 p.dark_relative * float(np.percentile(hsv[..., 2][new_mask], 75)))
        # the frames ran out with a re-acquisition still unconfirmed: nothing refuted it either
        yield from held

    def _second_opinion(self, step: tuple, rgb: np.ndarray, hsv: np.ndarray, prev_rgb: np.ndarray,
                        prev_box: Box, reference: np.ndarray) -> tuple:
        """The flow step's answer, or a stock tracker's box where the flow lost the lesion or carried it
        further than video moves in a frame. The proposer is started on the last frame that was followed
        and runs on until the flow has carried, unquestioned, for proposer_hold frames."""
        p = self.params
        result, _, _, hist = step
        carried = not result.lost
        jumped = carried and self._jumped(prev_box, result.box)
        if result.lost and result.reason not in REACQUIRABLE:
            return step
        if not (result.lost or jumped or self._proposer is not None):
            return step
        if self._proposer is None:
            self._proposer = BoxProposer(p.proposer, prev_rgb, prev_box)
        proposal = self._proposer.update(rgb)
        agree = carried and (proposal is None or box_iou(proposal, result.box) >= p.proposal_agree_iou)
        self._quiet = self._quiet + 1 if agree and not jumped else 0
        if self._quiet >= p.proposer_hold:
            self._proposer, self._quiet = None, 0
        if result.reason == "out_of_view" and proposal is not None and self._at_edge(proposal, rgb.shape):
            proposal = None  # the proposer stuck where the lesion left the view agrees that it left
        found = None if agree else self._reacquire(proposal, rgb, hsv, reference)
        if found is None:
            return step
        if carried and found[0].score / p.reacquired_score <= self._appearance(reference, hist) + p.switch_margin:
            return step
        return found

    def _reacquire(self, box: Box | None, rgb: np.ndarray, hsv: np.ndarray, reference: np.ndarray):
        """The proposer's box as a tracked frame, with a GrabCut mask as at the prompt, if the lesion's
        colour histogram is found in it. On real frames polyp and mucosa are too alike in colour for this
        to rule out the wall a lost stock tracker settles on; the confirmation by the flow that follows
        (propagate_iter) does that."""
        p = self.params
        if box is None:
            return None
        h, w = rgb.shape[:2]
        box = clip_box(box, w, h)
        if (box[2] - box[0]) * (box[3] - box[1]) < p.min_prompt_px:
            return None
        mask = self._initial_mask(rgb, box) & (hsv[..., 2] >= self._dark)
        if mask.sum() < p.min_area_px:
            return None
        hist = self._hist(hsv, mask)
        appearance = self._appearance(reference, hist)
        if appearance < p.min_reacquire_appearance:
            return None
        return MaskletFrame(box, mask, p.reacquired_score * appearance), mask, box, hist

    def _step(self, dis, prev_gray, gray, rgb, hsv, prev_mask, prev_box, reference, max_area, pad):
        p = self.params
        h, w = gray.shape
        x0, y0, x1, y1 = self._crop(prev_box, w, h)
        cur_c = np.ascontiguousarray(gray[y0:y1, x0:x1])
        prev_c = np.ascontiguousarray(prev_gray[y0:y1, x0:x1])
        cur_c = self._match_levels(cur_c, prev_c)
        flow_b = dis.calc(cur_c, prev_c, None)  # current -> previous
        flow_f = dis.calc(prev_c, cur_c, None)  # previous -> current
        pm = prev_mask[y0:y1, x0:x1]
        ys, xs = np.nonzero(pm)
        if xs.size < p.min_area_px:
            return MaskletFrame(prev_box, None, 0.0, True, "too_small"), None, prev_box, None
        # Where the previous mask pixels go, in frame coordinates, and how many leave the frame.
        fx = xs + flow_f[ys, xs, 0] + x0
        fy = ys + flow_f[ys, xs, 1] + y0
        inside = (fx >= 0) & (fx < w) & (fy >= 0) & (fy < h)
        left = 1.0 - inside.mean()
        # Forward-backward consistency over the textured pixels of the mask and its outline (inside a
        # flat, over-exposed blob DIS has nothing to lock on, and its errors there say nothing).
        fb = self._fb_consistency(prev_c, pm, flow_f, flow_b)
        # Carry the mask with the backward flow (every current pixel looks up where it came from).
        gx, gy = np.meshgrid(np.arange(x1 - x0, dtype=np.float32), np.arange(y1 - y0, dtype=np.float32))
        warped_crop = cv2.remap(pm.astype(np.uint8), gx + flow_b[..., 0], gy + flow_b[..., 1],
                                cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0
        warped_crop &= self._splat(xs, ys, flow_f, pm.shape)
        consistent = warped_crop & self._round_trip(gx, gy, flow_f, flow_b)
        if consistent.sum() >= 0.5 * warped_crop.sum():
            warped_crop = consistent
        warped = np.zeros_like(prev_mask)
        warped[y0:y1, x0:x1] = warped_crop
        lit = hsv[..., 2] >= self._dark
        warped &= lit
        revealed = self._revealed(gx, gy, flow_b, x0, y0, x1, y1, warped_crop, w, h) & lit & ~warped
        # Box moved by the median flow of consistent pixels, scaled by their spread.
        moved = self._moved_box(prev_box, xs + x0, ys + y0, fx, fy, inside)
        moved = clip_box(moved, w, h)
        if left >= p.out_of_view_flow_share:
            return MaskletFrame(moved, None, 0.0, True, "out_of_view"), None, moved, None
        area_w = float(warped.sum())
        touching = self._touches_border(warped, w, h) or self._touches_surround(warped)
        # A blurred or smeared frame can make the forward and backward flows disagree over a small
        # lesion, and their intersection collapses although nothing left the view: carry the previous
        # mask by the median motion instead, as a failing frame that the patience rule judges.
        collapsed = not touching and area_w < p.warp_collapse * xs.size
        if collapsed:
            shift = np.float32([[1, 0, (moved[0] + moved[2] - prev_box[0] - prev_box[2]) / 2],
                                [0, 1, (moved[1] + moved[3] - prev_box[1] - prev_box[3]) / 2]])
            warped = cv2.warpAffine(prev_mask.astype(np.uint8), shift, (w, h), flags=cv2.INTER_NEAREST) > 0
            warped &= lit
            area_w = float(warped.sum())
            revealed = np.zeros_like(warped)
        if area_w < p.min_area_px:
            return MaskletFrame(moved, None, 0.0, True, "too_small"), None, moved, None
        if touching and area_w < p.out_of_view_shrink * max_area:
            return MaskletFrame(moved, None, 0.0, True, "out_of_view"), None, moved, None
        mask = self._refine(rgb, warped, revealed) & lit
        area = float(mask.sum())
        upper = p.refine_max_ratio * (area_w + float((revealed & mask).sum()))
        if not (p.refine_min_ratio * area_w <= area <= upper):
            mask, area = warped, area_w
        mb = mask_box(mask)
        if mb is None:
            return MaskletFrame(moved, None, 0.0, True, "too_small"), None, moved, None
        mw, mh = mb[2] - mb[0], mb[3] - mb[1]
        from_mask = (mb[0] - pad[0] * mw, mb[1] - pad[1] * mh, mb[2] + pad[2] * mw, mb[3] + pad[3] * mh)
        if box_iou(from_mask, moved) < 0.3:  # the mask jumped: trust the flow-moved box
            from_mask = moved
        a = p.box_mask_weight
        box = clip_box(tuple(a * m + (1 - a) * v for m, v in zip(from_mask, moved, strict=True)), w, h)
        hist = self._hist(hsv, mask)
        appearance = self._appearance(reference, hist)
        washed = self._washed(hsv)
        washed = washed if washed - self._specular > p.washed_jump else 0.0
        score = float(np.clip(min(appearance, 1.0) * (0.5 + 0.5 * fb), 0.0, 1.0))
        reason = None
        if collapsed:
            reason = "warp_collapsed"
        elif washed > p.washed_fraction:
            reason = "washed_out"
        elif fb < p.min_fb_consistency:
            reason = "flow_inconsistent"
        elif appearance < p.min_appearance:
            reason = "appearance"
        if reason:
            return MaskletFrame(box, mask, score, True, reason), mask, box, hist
        return MaskletFrame(box, mask, score), mask, box, hist

    # ---- pieces ----------------------------------------------------------------------------------

    def prompt_mask(self, rgb: np.ndarray, hsv: np.ndarray, box: Box) -> np.ndarray:
        """The lesion's mask in the prompt frame (GrabCut in the box, the inscribed ellipse where it
        finds nothing), after learning that frame's black surround and what counts as dark."""
        p = self.params
        h, w = rgb.shape[:2]
        self._surround = self._dark_at_edge(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        # A lesion far down the lumen is itself dim: "dark" is relative to the lesion's own brightness,
        # and follows it as the lesion recedes into the lumen.
        bx0, by0, bx1, by1 = (int(round(v)) for v in box)
        lesion_v = float(np.percentile(hsv[by0:max(by0 + 1, by1), bx0:max(bx0 + 1, bx1), 2], 75))
        self._dark = min(float(p.dark_value), p.dark_relative * lesion_v)
        mask = self._initial_mask(rgb, box) & (hsv[..., 2] >= self._dark)
        if mask.sum() < p.min_area_px:
            mask = self._ellipse(box, h, w)
        return mask

    def _at_edge(self, box: Box, shape: tuple) -> bool:
        """The box touches the image edge or the scope's black surround, where a lesion leaves the view."""
        h, w = shape[:2]
        x0, y0, x1, y1 = (int(round(v)) for v in clip_box(box, w, h))
        if x0 <= 2 or y0 <= 2 or x1 >= w - 2 or y1 >= h - 2:
            return True
        edge = np.zeros((h, w), bool)
        edge[y0:y1, x0:x1] = True
        return self._touches_surround(edge)

    @staticmethod
    def _appearance(reference: np.ndarray, hist: np.ndarray) -> float:
        return 1.0 - float(cv2.compareHist(reference, hist, cv2.HISTCMP_BHATTACHARYYA))

    def _jumped(self, before: Box, after: Box) -> bool:
        """The box moved further in one frame than a lesion in video does: the flow may have locked on
        something else (frames far apart, a fast turn), and its answer needs a second opinion."""
        size = np.sqrt(max(1.0, (before[2] - before[0]) * (before[3] - before[1])))
        shift = np.hypot((after[0] + after[2] - before[0] - before[2]) / 2, (after[1] + after[3] - before[1] - before[3]) / 2)
        grow = np.sqrt(max(1.0, (after[2] - after[0]) * (after[3] - after[1]))) / size
        return bool(shift > self.params.jump_share * size or not 1 / self.params.jump_scale <= grow <= self.params.jump_scale)

    def _crop(self, box: Box, w: int, h: int) -> tuple[int, int, int, int]:
        p = self.params
        bw, bh = box[2] - box[0], box[3] - box[1]
        mx, my = max(p.context_px, p.context * bw), max(p.context_px, p.context * bh)
        return (max(0, int(box[0] - mx)), max(0, int(box[1] - my)), min(w, int(np.ceil(box[2] + mx))),
                min(h, int(np.ceil(box[3] + my))))

    def _initial_mask(self, rgb: np.ndarray, box: Box) -> np.ndarray:
        p = self.params
        h, w = rgb.shape[:2]
        x0, y0, x1, y1 = self._crop(box, w, h)
        crop = cv2.cvtColor(rgb[y0:y1, x0:x1], cv2.COLOR_RGB2BGR)
        rect = (int(box[0] - x0), int(box[1] - y0), max(1, int(box[2] - box[0])), max(1, int(box[3] - box[1])))
        gc = np.zeros(crop.shape[:2], np.uint8)
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        mask = np.zeros((h, w), bool)
        cv2.setRNGSeed(p.rng_seed)
        try:
            cv2.grabCut(crop, gc, rect, bgd, fgd, p.grabcut_iters_init, cv2.GC_INIT_WITH_RECT)
            fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
            mask[y0:y1, x0:x1] = self._largest_component(fg)
        except cv2.error:
            pass
        box_area = max(1.0, (box[2] - box[0]) * (box[3] - box[1]))
        if not (p.init_min_fill <= mask.sum() / box_area <= p.init_max_fill):
            # GrabCut found nothing sensible (flat colour, tiny box): the inscribed ellipse is the
            # least-assuming shape for a lesion drawn as a box.
            mask = self._ellipse(box, h, w)
        return mask

    @staticmethod
    def _ellipse(box: Box, h: int, w: int) -> np.ndarray:
        mask = np.zeros((h, w), np.uint8)
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        cv2.ellipse(mask, (round(cx), round(cy)), (max(1, round((box[2] - box[0]) / 2)),
                    max(1, round((box[3] - box[1]) / 2))), 0, 0, 360, 1, -1)
        return mask > 0

    def _dark_at_edge(self, gray: np.ndarray) -> np.ndarray:
        """Dark regions touching the image edge: the black surround of the optics (octagon, circle)."""
        dark = (gray < self.params.surround_value).astype(np.uint8)
        n, labels = cv2.connectedComponents(dark, connectivity=8)
        edge = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))) - {0}
        return np.isin(labels, list(edge)) if edge else np.zeros(gray.shape, bool)

    def _touches_surround(self, mask: np.ndarray) -> bool:
        if not self._surround.any():
            return False
        near = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        return bool((near & self._surround).any())

    def _revealed(self, gx, gy, flow_b, x0, y0, x1, y1, warped_crop, w, h) -> np.ndarray:
        """Pixels next to the warped mask whose source lay outside the view: what the previous frame
        could not show. A lesion sliding in at the edge grows into them; GrabCut decides which are lesion."""
        sx = gx + flow_b[..., 0] + x0
        sy = gy + flow_b[..., 1] + y0
        outside = (sx < 0) | (sx >= w) | (sy < 0) | (sy >= h)
        if self._surround.any():
            cx = np.clip(np.round(sx).astype(int), 0, w - 1)
            cy = np.clip(np.round(sy).astype(int), 0, h - 1)
            outside |= self._surround[cy, cx]
        out = np.zeros((h, w), bool)
        if not outside.any() or not warped_crop.any():
            return out
        reach = int(np.ceil(np.abs(flow_b[warped_crop]).max())) + 3
        near = cv2.dilate(warped_crop.astype(np.uint8), np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)) > 0
        out[y0:y1, x0:x1] = outside & near
        return out

    def _refine(self, rgb: np.ndarray, warped: np.ndarray, maybe: np.ndarray | None = None) -> np.ndarray:
        """GrabCut seeded by the warped mask: its eroded core is lesion, a ring around it is maybe-wall."""
        p = self.params
        h, w = warped.shape
        mb = mask_box(warped | maybe) if maybe is not None else mask_box(warped)
        x0, y0, x1, y1 = self._crop(mb, w, h)
        wm = warped[y0:y1, x0:x1].astype(np.uint8)
        size = max(3, int(0.15 * min(mb[2] - mb[0], mb[3] - mb[1])) | 1)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        core = cv2.erode(wm, kernel)
        grow = max(1, int(round(p.refine_grow * max(mb[2] - mb[0], mb[3] - mb[1]))))
        ring = cv2.dilate(wm, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1)))
        gc = np.full(wm.shape, cv2.GC_BGD, np.uint8)
        gc[ring > 0] = cv2.GC_PR_BGD
        gc[wm > 0] = cv2.GC_PR_FGD
        # The pixel ring just outside is the outline's mixed lesion/wall pixels, which the warp tends to
        # lose (they sit on the motion boundary): GrabCut decides them afresh instead of presuming wall.
        gc[(cv2.dilate(wm, np.ones((3, 3), np.uint8)) > 0) & (wm == 0)] = cv2.GC_PR_FGD
        gc[core > 0] = cv2.GC_FGD
        if maybe is not None:
            gc[maybe[y0:y1, x0:x1] & (wm == 0)] = cv2.GC_PR_BGD
        if not (gc == cv2.GC_FGD).any() or (gc == cv2.GC_BGD).sum() < 16:
            return warped
        crop = cv2.cvtColor(rgb[y0:y1, x0:x1], cv2.COLOR_RGB2BGR)
        # GrabCut's cost grows with the crop: a large lesion is decided on a copy shrunk until its mask
        # box is refine_lesion_px on the shorter side (its outline keeps what the box needs); small
        # lesions, whose outline is a few pixels, are decided at full size
        scale = min(1.0, p.refine_lesion_px / max(1.0, min(mb[2] - mb[0], mb[3] - mb[1])))
        if scale < 1.0:
            size = (max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale)))
            crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
            gc = cv2.resize(gc, size, interpolation=cv2.INTER_NEAREST)
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.setRNGSeed(p.rng_seed)
        try:
            cv2.grabCut(crop, gc, None, bgd, fgd, p.grabcut_iters_step, cv2.GC_INIT_WITH_MASK)
        except cv2.error:
            return warped
        fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        if scale < 1.0:
            fg = cv2.resize(fg.astype(np.uint8), (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST) > 0
        out = np.zeros_like(warped)
        out[y0:y1, x0:x1] = self._largest_component(fg)
        return out

    def _fb_consistency(self, prev_c: np.ndarray, pm: np.ndarray, flow_f: np.ndarray,
                        flow_b: np.ndarray) -> float:
        p = self.params
        near = cv2.dilate(pm.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        gx = cv2.Sobel(prev_c, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(prev_c, cv2.CV_32F, 0, 1, ksize=3)
        textured = near & (np.hypot(gx, gy) > p.texture_min_gradient)
        ys, xs = np.nonzero(textured)
        if xs.size < max(10, p.min_textured_share * near.sum()):
            return 1.0
        hc, wc = pm.shape
        cx = np.round(xs + flow_f[ys, xs, 0]).astype(int)
        cy = np.round(ys + flow_f[ys, xs, 1]).astype(int)
        ok = (cx >= 0) & (cx < wc) & (cy >= 0) & (cy < hc)
        if not ok.any():
            return 1.0  # everything flowed out of the crop: the out-of-view guard decides
        back = flow_b[cy[ok], cx[ok]]
        err = np.hypot(back[:, 0] + flow_f[ys[ok], xs[ok], 0], back[:, 1] + flow_f[ys[ok], xs[ok], 1])
        speed = np.hypot(flow_f[ys[ok], xs[ok], 0], flow_f[ys[ok], xs[ok], 1])
        return float((err < np.maximum(p.fb_tolerance_px, p.fb_tolerance_rel * speed)).mean())

    def _round_trip(self, gx, gy, flow_f, flow_b) -> np.ndarray:
        """Current pixels whose backward flow, followed forward again, comes back to them. Near the view's
        edge and across a fold DIS has no data and fills in, and that filling smears the mask into a
        trail along the lesion's path; where half the mask fails (a blurred frame) the test is skipped."""
        p = self.params
        ff = cv2.remap(flow_f, gx + flow_b[..., 0], gy + flow_b[..., 1], cv2.INTER_LINEAR)
        err = np.hypot(ff[..., 0] + flow_b[..., 0], ff[..., 1] + flow_b[..., 1])
        return err < np.maximum(p.warp_fb_px, p.fb_tolerance_rel * np.hypot(flow_b[..., 0], flow_b[..., 1]))

    @staticmethod
    def _match_levels(cur: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """The current crop with the previous crop's mean and contrast. DIS assumes constant brightness;
        fluid clearing, a flare fading or the light's automatic gain change it over the whole view at once,
        and the flow would then lock on nothing."""
        mc, sc = cv2.meanStdDev(cur)
        mp, sp = cv2.meanStdDev(prev)
        gain = float(sp[0, 0]) / max(float(sc[0, 0]), 1.0)
        # addWeighted saturates to 0..255; convertScaleAbs would reflect negative values (|a*x + b|) and
        # turn the dark lumen bright exactly when the gain is above 1 (haze, blur).
        return cv2.addWeighted(cur, gain, cur, 0.0, float(mp[0, 0]) - gain * float(mc[0, 0]))

    @staticmethod
    def _splat(xs, ys, flow_f, shape) -> np.ndarray:
        """Where the previous mask's pixels land by the forward flow, holes closed. DIS smooths the flow
        across the lesion's outline, so under fast motion the backward lookup also pulls in the wall the
        lesion uncovered; the wall's own pixels never land there going forward."""
        hc, wc = shape
        cx = np.round(xs + flow_f[ys, xs, 0]).astype(int)
        cy = np.round(ys + flow_f[ys, xs, 1]).astype(int)
        ok = (cx >= 0) & (cx < wc) & (cy >= 0) & (cy < hc)
        out = np.zeros(shape, np.uint8)
        out[cy[ok], cx[ok]] = 1
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        return cv2.morphologyEx(cv2.dilate(out, k), cv2.MORPH_CLOSE, k) > 0

    @staticmethod
    def _largest_component(fg: np.ndarray) -> np.ndarray:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
        if n <= 1:
            return fg.astype(bool)
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        return labels == best

    def _hist(self, hsv: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """H-S histogram of the mask, saturation taken relative to the view's median: fluid, haze or a
        change of light desaturate lesion and wall alike, and must not read as a change of lesion."""
        small = hsv[::4, ::4]
        lit = (small[..., 2] >= self._dark) & ~self._surround[::4, ::4]
        median_s = float(np.median(small[..., 1][lit])) if lit.any() else 128.0
        sat = cv2.convertScaleAbs(hsv[..., 1], alpha=self.params.hist_sat_centre / max(median_s, 8.0))
        hist = cv2.calcHist([hsv[..., 0], sat], [0, 1], mask.astype(np.uint8), [16, 8], [0, 180, 0, 256])
        total = float(hist.sum())
        return hist / total if total > 0 else hist

    def _washed(self, hsv: np.ndarray) -> float:
        """Specular share of the lit view. A lesion close to the light turns white by itself and stays
        trackable by its outline; a water jet or flare whitens the whole view, and that ends a masklet."""
        p = self.params
        small = hsv[::4, ::4]
        inside = ~self._surround[::4, ::4]
        if not inside.any():
            return 0.0
        spec = (small[..., 2] >= p.specular_value * 255) & (small[..., 1] <= p.specular_saturation * 255)
        return float(spec[inside].mean())

    @staticmethod
    def _touches_border(mask: np.ndarray, w: int, h: int, margin: int = 2) -> bool:
        return bool(mask[:margin].any() or mask[-margin:].any() or mask[:, :margin].any() or mask[:, -margin:].any())

    def _moved_box(self, box: Box, xs, ys, fx, fy, inside) -> Box:
        """The previous box shifted by the median motion and scaled by the change in spread."""
        if inside.sum() < 3:
            inside = np.ones_like(inside)
        dx, dy = float(np.median(fx - xs)), float(np.median(fy - ys))
        sx0, sy0 = np.std(xs), np.std(ys)
        sx1, sy1 = np.std(fx[inside]), np.std(fy[inside])
        spread0 = np.hypot(sx0, sy0)
        scale = float(np.clip(np.hypot(sx1, sy1) / spread0, 0.8, 1.25)) if spread0 > 1 and inside.all() else 1.0
        cx, cy = (box[0] + box[2]) / 2 + dx, (box[1] + box[3]) / 2 + dy
        hw, hh = (box[2] - box[0]) / 2 * scale, (box[3] - box[1]) / 2 * scale
        return (cx - hw, cy - hh, cx + hw, cy + hh)
