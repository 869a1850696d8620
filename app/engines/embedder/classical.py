"""Classical appearance engine for Layer 4: colour + texture histograms over the lesion mask, and SIFT
feature-match verification between two views. CPU only, no weights.

Embedding: four histogram blocks over the masked lesion pixels (specular highlights removed):
hue-saturation (HSV), a*b* chroma (Lab), and uniform LBP at radius 1 and 2 on the grey image rescaled so
the lesion is about `texture_size` px across. Brightness (V, L*) is left out on purpose: it follows the
distance to the light, not the lesion. Each block is a probability histogram stored as its square root;
the blocks are scaled by sqrt(block weight) and concatenated, so the dot product of two embeddings is
the weighted mean Bhattacharyya coefficient of the blocks, in [0, 1].

Verification: SIFT keypoints inside the (dilated) mask of each crop, Lowe ratio test both ways (mutual
matches only), then a RANSAC homography (a lesion is a small, roughly planar patch); the number of
inliers is the evidence."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from app.engines.base import Embedder

_LBP_UNIFORM_BINS = 10  # 9 uniform patterns of 8 neighbours (by number of set bits) + 1 non-uniform


@dataclass(frozen=True)
class ClassicalEmbedderParams:
    hs_bins: tuple[int, int] = (16, 8)
    ab_bins: tuple[int, int] = (16, 16)
    # Share of each block (hue-sat, a*b*, LBP r1, LBP r2) in the similarity. Hue-saturation carries most:
    # on smooth lesion surfaces LBP is near-constant and a*b* saturates, and uniform weights let those
    # blocks lift every pair towards 1 (measured on synthetic procedures, seed 7).
    block_weights: tuple[float, float, float, float] = (0.55, 0.25, 0.1, 0.1)
    texture_size: int = 96  # px across the lesion before LBP
    specular_value: float = 0.92  # V above this with S below `specular_saturation` = highlight
    specular_saturation: float = 0.25
    min_pixels: int = 16  # fewer masked pixels than this -> the whole crop is used
    sift_features: int = 400
    sift_size: int = 160  # crops are rescaled so the lesion is about this many px across before SIFT
    ratio: float = 0.8
    ransac_px: float = 4.0
    mask_dilate: float = 0.15  # dilate the mask by this share of the lesion size for keypoints


def _valid_mask(crop: np.ndarray, mask: np.ndarray | None, p: ClassicalEmbedderParams) -> np.ndarray:
    h, w = crop.shape[:2]
    m = np.ones((h, w), bool) if mask is None else np.asarray(mask, bool)
    if m.shape != (h, w):
        raise ValueError(f"mask shape {m.shape} differs from crop {crop.shape[:2]}")
    if m.sum() < p.min_pixels:
        m = np.ones((h, w), bool)
    return m


def _lesion_scale(mask: np.ndarray, target: int) -> float:
    ys, xs = np.nonzero(mask)
    extent = max(int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1), 1)
    return target / extent


def _uniform_lbp(gray: np.ndarray, radius: int) -> np.ndarray:
    """Rotation-invariant uniform LBP code per pixel (0..9), 8 neighbours at `radius` (integer offsets)."""
    g = gray.astype(np.int16)
    pad = np.pad(g, radius, mode="edge")
    h, w = g.shape
    offsets = [(-radius, 0), (-radius, radius), (0, radius), (radius, radius),
               (radius, 0), (radius, -radius), (0, -radius), (-radius, -radius)]
    bits = np.stack([(pad[radius + dy:radius + dy + h, radius + dx:radius + dx + w] >= g) for dy, dx in offsets])
    transitions = (bits != np.roll(bits, 1, axis=0)).sum(axis=0)
    ones = bits.sum(axis=0)
    return np.where(transitions <= 2, ones, _LBP_UNIFORM_BINS - 1).astype(np.int64)


def _block(values: np.ndarray, bins: int) -> np.ndarray:
    hist = np.bincount(values, minlength=bins)[:bins].astype(np.float64)
    total = hist.sum()
    if total == 0:
        return np.full(bins, 1.0 / np.sqrt(bins))
    return np.sqrt(hist / total)


class ClassicalEmbedder(Embedder):
    name = "classical-hist-lbp-sift"
    version = "2"  # 2: verification counts one-to-one (mutual) matches only

    def __init__(self, params: ClassicalEmbedderParams | None = None, **_: object) -> None:
        self.params = params or ClassicalEmbedderParams()
        self._sift = cv2.SIFT_create(nfeatures=self.params.sift_features)
        self._matcher = cv2.BFMatcher(cv2.NORM_L2)

    def info(self) -> dict[str, object]:
        return {"name": self.name, "version": self.version, "params": self.params.__dict__}

    # --- embedding -------------------------------------------------------------------------------
    def embed(self, crops: list[np.ndarray], masks: list[np.ndarray | None] | None = None) -> np.ndarray:
        masks = list(masks) if masks is not None else [None] * len(crops)
        if len(masks) != len(crops):
            raise ValueError("one mask per crop (or none at all)")
        rows = [self._embed_one(c, m) for c, m in zip(crops, masks, strict=True)]
        if not rows:
            return np.zeros((0, self.dim), np.float32)
        return np.stack(rows).astype(np.float32)

    @property
    def dim(self) -> int:
        p = self.params
        return p.hs_bins[0] * p.hs_bins[1] + p.ab_bins[0] * p.ab_bins[1] + 2 * _LBP_UNIFORM_BINS

    def _embed_one(self, crop: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        p = self.params
        if crop.ndim != 3 or crop.shape[2] != 3 or crop.dtype != np.uint8:
            raise ValueError("crops must be RGB uint8 (h, w, 3)")
        m = _valid_mask(crop, mask, p)
        hsv = cv2.cvtColor(crop, cv2.COLOR_RGB2HSV_FULL)
        hue, sat, val = (hsv[..., i].astype(np.float64) / 255.0 for i in range(3))
        specular = (val > p.specular_value) & (sat < p.specular_saturation)
        colour = m & ~specular
        if colour.sum() < p.min_pixels:
            colour = m
        hb, sb = p.hs_bins
        hs_idx = (np.minimum((hue * hb).astype(int), hb - 1) * sb + np.minimum((sat * sb).astype(int), sb - 1))
        lab = cv2.cvtColor(crop, cv2.COLOR_RGB2LAB)
        ab_a, ab_b = p.ab_bins
        ia = np.minimum(lab[..., 1].astype(int) * ab_a // 256, ab_a - 1)
        ib = np.minimum(lab[..., 2].astype(int) * ab_b // 256, ab_b - 1)
        blocks = [_block(hs_idx[colour], hb * sb), _block((ia * ab_b + ib)[colour], ab_a * ab_b)]

        scale = _lesion_scale(m, p.texture_size)
        gray = cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY)
        size = (max(8, int(round(crop.shape[1] * scale))), max(8, int(round(crop.shape[0] * scale))))
        gray_s = cv2.resize(gray, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
        m_s = cv2.resize(colour.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
        if m_s.sum() < p.min_pixels:
            m_s = np.ones_like(m_s)
        for radius in (1, 2):
            blocks.append(_block(_uniform_lbp(gray_s, radius)[m_s], _LBP_UNIFORM_BINS))
        w = np.asarray(p.block_weights, dtype=np.float64)
        w = w / w.sum()
        return np.concatenate([np.sqrt(wk) * b for wk, b in zip(w, blocks, strict=True)])

    # --- verification ----------------------------------------------------------------------------
    def features(self, crop: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(keypoint xy (K, 2) in rescaled-crop pixels, SIFT descriptors (K, 128) or None)."""
        p = self.params
        m = _valid_mask(crop, mask, p)
        scale = min(_lesion_scale(m, p.sift_size), 4.0)
        size = (max(16, int(round(crop.shape[1] * scale))), max(16, int(round(crop.shape[0] * scale))))
        gray = cv2.resize(cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY), size, interpolation=cv2.INTER_LINEAR)
        m_s = cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
        k = max(3, int(round(p.mask_dilate * p.sift_size)) | 1)
        m_s = cv2.dilate(m_s, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        gray = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(4, 4)).apply(gray)
        kps, desc = self._sift.detectAndCompute(gray, m_s * 255)
        xy = np.array([kp.pt for kp in kps], np.float32).reshape(-1, 2)
        return xy, desc

    def _ratio_matches(self, da: np.ndarray, db: np.ndarray) -> list:
        return [pair[0] for pair in self._matcher.knnMatch(da, db, k=2)
                if len(pair) == 2 and pair[0].distance < self.params.ratio * pair[1].distance]

    def inliers(self, fa: tuple[np.ndarray, np.ndarray | None], fb: tuple[np.ndarray, np.ndarray | None]) -> int:
        (xa, da), (xb, db) = fa, fb
        if da is None or db is None or len(da) < 4 or len(db) < 4:
            return 0
        # One-to-one correspondences only: a's keypoint and b's must each be the other's ratio-test
        # match. A one-way match lets many keypoints of one view land on a few of the other, and RANSAC
        # then fits a homography to that pile: different smooth synthetic polyps scored 12-43 "inliers"
        # (one with 33 keypoints matched 43 times), more than the same polyp's tracks (at most 14);
        # mutual matches leave at most 9 for either there (app.synth seeds 71, 73, 79 at realistic speed).
        good = self._ratio_matches(da, db)
        back = {m.queryIdx: m.trainIdx for m in self._ratio_matches(db, da)}
        good = [m for m in good if back.get(m.trainIdx) == m.queryIdx]
        if len(good) < 4:
            return 0
        src = xa[[g.queryIdx for g in good]]
        dst = xb[[g.trainIdx for g in good]]
        H, inl = cv2.findHomography(src, dst, cv2.RANSAC, self.params.ransac_px)
        # no model, no support: the mask is not read then (findFundamentalMat leaves it unwritten in
        # that case, see app/pipeline/topology/geometry.py; findHomography zeroes it today)
        if H is None or inl is None:
            return 0
        return int(np.count_nonzero(inl))
