"""Classical place descriptor that needs no weights: VLAD over dense RootSIFT with a codebook learnt on
the procedure itself, plus an illumination-flattened thumbnail (SeqSLAM-style).

The endoscope's light moves with the camera, so raw intensity mostly encodes distance to the wall;
flattening divides that out before the thumbnail is compared. Local SIFT statistics (VLAD) carry the
mucosa texture and vessel pattern, which is what identifies a place."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from scipy import sparse

from app.engines.base import Descriptor


@dataclass(frozen=True)
class ClassicalParams:
    sift_width: int = 128            # dense SIFT runs on a frame this wide
    grid_step: int = 10              # pixels between dense keypoints at sift_width
    patch_size: float = 20.0         # SIFT support at sift_width
    radial_orientation: bool = True  # gradient angles relative to the radial direction (roll-invariant)
    pool_sigma: float = 1.5          # orientation-map pooling, in cells
    clusters: int = 16               # VLAD codebook size (k-means on this procedure)
    pca_dims: int = 192              # VLAD (clusters*128) projected to this, learnt on this procedure
    thumb_size: tuple[int, int] = (20, 17)   # (w, h) of the flattened thumbnail
    thumb_weight: float = 0.15       # share of the cosine similarity that comes from the thumbnail
    flatten_sigma: float = 0.12      # illumination blur, fraction of the frame width
    # Lumen-centred ring spectrum: polar samples around the lumen (the darkest blob: the scope looks
    # down it), FFT magnitude along each ring. Roll of the scope only shifts the phase, and centring on
    # the lumen rather than the image removes most of the viewpoint's offset; on app.synth procedures
    # it lifts top-1 retrieval of withdrawal frames within 10 mm from 0.37 to 0.92 (seed 7; 0.89 seed 11).
    # Share of the cosine from the ring spectrum: None learns it on the procedure (procedure_weight:
    # each part weighted by how far its similarity of frames weight_lags apart stands above its
    # similarity of frames far apart, in units of the latter's variance); 0 turns the spectrum off.
    # A fixed 0.85 suited app.synth (top-1 sequence retrieval of withdrawal frames within 20 mm 1.00
    # against 0.92 for VLAD alone) and not the independent renderer, whose folds repeat along a plain
    # tube (0.64-0.69 against 0.78-0.82). Learnt, it comes out 0.33-0.36 on app.synth and 0.36-0.37
    # there, and top-1 is 0.98-1.00 and 0.80-0.83.
    polar_weight: float | None = None
    # 'a little apart', registry frames: the span of the sequence matcher's window (2 * 5 taps * a
    # seq_step of 4-8), over which a place's look has to hold for a re-pass to be recognised. Lags
    # (2, 4, 8, 16) favour what holds only between neighbouring frames (app.synth: 0.17-0.22, top-1
    # down to 0.95)
    weight_lags: tuple[int, ...] = (16, 32, 64)
    weight_far: int = 300            # registry frames: 'far apart' (mostly other places)
    polar_width: int = 128
    polar_rings: int = 16
    polar_angles: int = 64
    polar_freqs: int = 10
    polar_radii: tuple[float, float] = (0.06, 0.9)   # ring radii, fraction of the width (geometric)
    lumen_blur: float = 0.04          # lumen search blur, fraction of the width
    lumen_percentile: float = 2.0     # the darkest this many percent of the FOV is the lumen
    codebook_descriptors: int = 20000
    pca_frames: int = 1500
    seed: int = 0


@dataclass
class LocalFeatures:
    """Per-frame features kept between the decode pass and the encoding (compact on purpose)."""
    sift: np.ndarray                 # (n, 128) uint8 RootSIFT * 255
    thumb: np.ndarray                # (t,) float16 unit-norm flattened thumbnail
    polar: np.ndarray | None = None  # (3 * rings * freqs,) float16 log ring spectrum


@dataclass
class _Model:
    centers: np.ndarray              # (k, 128) float32
    pca_mean: np.ndarray             # (k*128,) float32
    pca_basis: np.ndarray            # (k*128, d) float32
    polar_mean: np.ndarray | None = None
    polar_std: np.ndarray | None = None
    polar_weight: float = 0.0        # the share used (learnt by fit unless the params fix it)
    weight_evidence: dict[str, float] | None = None


def flatten_illumination(grey: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """grey / local mean brightness inside the mask (normalised convolution ignores the border)."""
    g = grey.astype(np.float32)
    m = mask.astype(np.float32)
    blur_g = cv2.GaussianBlur(g * m, (0, 0), sigma)
    blur_m = cv2.GaussianBlur(m, (0, 0), sigma)
    flat = (g + 1.0) / (blur_g / np.maximum(blur_m, 1e-3) + 1.0)
    return np.where(mask, flat, 0.0).astype(np.float32)


class ClassicalDescriptor(Descriptor):
    name = "classical"
    version = "vlad-rootsift+flatthumb+lumenrings/3"

    def __init__(self, params: ClassicalParams | None = None, **_: Any):
        self.params = params or ClassicalParams()
        # the frame shape and the mask object the grid was built for. The mask itself is held, not its
        # id(): a freed mask's id is handed to the next array, and a reused descriptor then kept the
        # old mask's grid for another procedure's field of view
        self._grid_for: tuple[tuple[int, int], np.ndarray | None] | None = None
        self._masks: dict[str, np.ndarray] = {}
        self.model: _Model | None = None

    # ---- per-frame extraction (runs inside the decode loop, so it must be cheap) ----
    def _prepare(self, shape: tuple[int, int], mask: np.ndarray | None) -> None:
        if self._grid_for is not None and self._grid_for[0] == shape and self._grid_for[1] is mask:
            return
        p = self.params
        h, w = shape
        sw = min(p.sift_width, w)
        sh = max(8, round(h * sw / w))
        full = np.ones((h, w), dtype=bool) if mask is None else mask
        small_mask = cv2.resize(full.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST).astype(bool)
        half = p.patch_size / 2
        cy, cx = np.meshgrid(np.arange(half, sh - half + 1e-6, p.grid_step),
                             np.arange(half, sw - half + 1e-6, p.grid_step), indexing="ij")
        cy, cx = cy.ravel(), cx.ravel()
        # keep only keypoints whose whole patch lies inside the field of view
        k = int(p.patch_size) // 2 * 2 + 1
        inner = cv2.erode(small_mask.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
        keep = inner[cy.astype(int), cx.astype(int)]
        if keep.sum() >= 8:   # tiny or odd masks: fall back to the whole small frame
            cy, cx = cy[keep], cx[keep]
        cell = max(1, int(round(p.patch_size / 4)))
        offs = (np.arange(4) - 1.5) * cell
        # the 4x4 spatial cells of every keypoint, as indices into the grid of pooled cells: (n, 16)
        sy = np.clip(np.floor((cy[:, None, None] + offs[None, :, None]) / cell), 0, None).astype(np.intp)
        sx = np.clip(np.floor((cx[:, None, None] + offs[None, None, :]) / cell), 0, None).astype(np.intp)
        self._cells = (np.broadcast_to(sy, (cy.size, 4, 4)).reshape(cy.size, 16),
                       np.broadcast_to(sx, (cy.size, 4, 4)).reshape(cy.size, 16))
        self._cell = cell
        ch, cw = sh // cell, sw // cell
        yy, xx = np.mgrid[0:ch * cell, 0:cw * cell]
        self._cell_id = ((yy // cell) * cw + xx // cell).ravel()
        self._polar = (np.arctan2(yy - sh / 2, xx - sw / 2).ravel() % (2 * np.pi)).astype(np.float32)
        self._small = (sw, sh)
        fw = max(p.thumb_size[0] * 3, 48)
        fh = max(8, round(h * fw / w))
        tw, th = p.thumb_size
        self._flat_size = (fw, fh)
        self._masks = {
            "flat": cv2.resize(full.astype(np.uint8), (fw, fh), interpolation=cv2.INTER_AREA) > 0,
            "thumb": cv2.resize(full.astype(np.uint8), (tw, th), interpolation=cv2.INTER_AREA) > 0,
        }
        self._grid_for = (shape, mask)
        pw = min(p.polar_width, w)
        ph = max(8, round(h * pw / w))
        self._polar_size = (pw, ph)
        self._polar_mask = cv2.resize(full.astype(np.uint8), (pw, ph), interpolation=cv2.INTER_NEAREST) > 0
        self._radii = np.geomspace(p.polar_radii[0], p.polar_radii[1], p.polar_rings) * pw
        theta = np.linspace(0, 2 * np.pi, p.polar_angles, endpoint=False)
        self._cos, self._sin = np.cos(theta), np.sin(theta)

    def _ring_spectrum(self, rgb: np.ndarray) -> np.ndarray:
        """Log FFT magnitude along rings around the lumen, of log brightness and two chromaticities."""
        p = self.params
        pw, ph = self._polar_size
        small = cv2.resize(rgb, (pw, ph), interpolation=cv2.INTER_AREA).astype(np.float32)
        # channel sums by hand: numpy's reduction over a length-3 axis cost more than the rest of the
        # ring spectrum (the same values: a sum of three is sequential either way)
        total = small[:, :, 0] + small[:, :, 1] + small[:, :, 2]
        grey = total / np.float32(3.0)
        inside = self._polar_mask
        blur = cv2.GaussianBlur(grey, (0, 0), p.lumen_blur * pw)
        vals = blur[inside]
        if vals.size:
            dark = inside & (blur <= np.percentile(vals, p.lumen_percentile))
            ys, xs = np.nonzero(dark)
            cy, cx = float(ys.mean()), float(xs.mean())
        else:
            cy, cx = ph / 2, pw / 2
        xm = (cx + self._radii[:, None] * self._cos[None, :]).astype(np.float32)
        ym = (cy + self._radii[:, None] * self._sin[None, :]).astype(np.float32)
        valid = cv2.remap(inside.astype(np.float32), xm, ym, cv2.INTER_NEAREST, borderValue=0) > 0.5
        weight = valid.astype(np.float32)
        total = total + 1e-3
        out = []
        for chan in (np.log(grey + 8.0), small[:, :, 0] / total, small[:, :, 1] / total):
            ring = cv2.remap(chan.astype(np.float32), xm, ym, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            # outside the field of view a ring holds its own mean: no edge of the mask in the spectrum
            mean = (ring * weight).sum(axis=1) / np.maximum(weight.sum(axis=1), 1.0)
            ring = np.where(valid, ring, mean[:, None])
            out.append(np.abs(np.fft.rfft(ring, axis=1))[:, :p.polar_freqs] / p.polar_angles)
        return np.log(np.concatenate([o.ravel() for o in out]) + 1e-3).astype(np.float16)

    def _dense_sift(self, small: np.ndarray) -> np.ndarray:
        """SIFT-layout descriptors (4x4 cells x 8 orientations) on a fixed grid, vectorised.

        OpenCV's SIFT.compute builds a full scale pyramid per call (~12 ms at 160 px); the dense,
        single-scale variant (as VLFeat's dsift) needs only gradients and box-pooled orientation maps."""
        g = small.astype(np.float32)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=1)
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=1)
        mag, ang = cv2.cartToPolar(gx, gy)
        c = self._cell
        h, w = g.shape
        ch, cw = h // c, w // c
        mag, ang = mag[:ch * c, :cw * c].ravel(), ang[:ch * c, :cw * c].ravel()
        if self.params.radial_orientation:
            # orientation relative to the direction away from the image centre: an endoscope looks down
            # the lumen, so this frame of reference turns with the scope's roll
            ang = (ang - self._polar) % (2 * np.pi)
        ang = ang * (8 / (2 * np.pi))
        lo = np.floor(ang).astype(np.intp) % 8
        frac = ang - np.floor(ang)
        cell_id = self._cell_id
        # soft orientation binning (two nearest of 8 bins) and cell pooling in two bincounts
        size = ch * cw * 8
        hist = np.bincount(cell_id * 8 + lo, weights=mag * (1 - frac), minlength=size)
        hist += np.bincount(cell_id * 8 + (lo + 1) % 8, weights=mag * frac, minlength=size)
        cells = hist.reshape(ch, cw, 8).astype(np.float32)
        # Gaussian pooling over neighbouring cells: descriptors change smoothly as the wall slides by
        sigma = self.params.pool_sigma
        pooled = np.dstack([cv2.GaussianBlur(np.ascontiguousarray(cells[:, :, k:k + 4]), (0, 0), sigma)
                            for k in (0, 4)])
        sy, sx = self._cells
        out = pooled[np.minimum(sy, ch - 1), np.minimum(sx, cw - 1)]   # (n, 16, 8)
        n = sy.shape[0]
        # separable filters leave tiny negative values; RootSIFT's sqrt needs them at zero
        return np.maximum(out.reshape(n, 128), 0.0)

    def extract(self, frame: np.ndarray, mask: np.ndarray | None = None) -> LocalFeatures:
        p = self.params
        self._prepare(frame.shape[:2], mask)
        grey = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        small = cv2.resize(grey, self._small, interpolation=cv2.INTER_AREA)
        desc = self._dense_sift(small)
        desc = desc / np.maximum(desc.sum(axis=1, keepdims=True), 1e-6)
        root = np.sqrt(desc)                        # RootSIFT: Hellinger kernel via L1 + sqrt
        sift = np.clip(root * 255.0 + 0.5, 0, 255).astype(np.uint8)

        tiny = cv2.resize(small, self._flat_size, interpolation=cv2.INTER_AREA)
        flat = flatten_illumination(tiny, self._masks["flat"], p.flatten_sigma * self._flat_size[0])
        tw, th = p.thumb_size
        thumb = cv2.resize(flat, (tw, th), interpolation=cv2.INTER_AREA)
        v = thumb[self._masks["thumb"]].astype(np.float32)
        v = v - v.mean()
        v = v / max(float(np.linalg.norm(v)), 1e-6)
        polar = self._ring_spectrum(frame) if p.polar_weight is None or p.polar_weight > 0 else None
        return LocalFeatures(sift=sift, thumb=v.astype(np.float16), polar=polar)

    # ---- the per-procedure model ----
    def fit(self, features: list[LocalFeatures]) -> None:
        p = self.params
        rng = np.random.default_rng(p.seed)
        counts = np.array([f.sift.shape[0] for f in features])
        total = int(counts.sum())
        if total < p.clusters * 4:
            raise ValueError(f"too few local features ({total}) in the whole video to learn a {p.clusters}-word "
                             "codebook: its frames show almost no texture to recognise places by (blank, dark "
                             "or very narrow frames)")
        per_frame = max(1, int(np.ceil(p.codebook_descriptors / max(len(features), 1))))
        sample = []
        for f in features:
            if f.sift.shape[0] == 0:
                continue
            take = rng.choice(f.sift.shape[0], size=min(per_frame, f.sift.shape[0]), replace=False)
            sample.append(f.sift[take])
        data = np.concatenate(sample).astype(np.float32) / 255.0
        if data.shape[0] > p.codebook_descriptors:
            data = data[rng.choice(data.shape[0], p.codebook_descriptors, replace=False)]
        cv2.setRNGSeed(p.seed)
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-4)
        _, _, centers = cv2.kmeans(data, p.clusters, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
        centers = centers.astype(np.float32)
        pick = self._weight_sample(len(features), rng)
        raw = self._vlad([features[i] for i in pick], centers)
        mean = raw.mean(axis=0)
        dims = max(1, min(p.pca_dims, raw.shape[0] - 1, raw.shape[1]))
        # PCA through the (frames x frames) Gram matrix: far cheaper than an SVD of frames x k*128
        xc = (raw - mean).astype(np.float64)
        vals, vecs = np.linalg.eigh(xc @ xc.T)
        order = np.argsort(vals)[::-1][:dims]
        basis = xc.T @ (vecs[:, order] / np.sqrt(np.maximum(vals[order], 1e-12)))
        pm = ps = None
        polar_on = p.polar_weight is None or p.polar_weight > 0
        if polar_on and features[0].polar is not None:
            spectra = np.stack([f.polar for f in features]).astype(np.float32)
            pm, ps = spectra.mean(axis=0), spectra.std(axis=0) + 1e-6
        self.model = _Model(centers, mean.astype(np.float32), basis.astype(np.float32), pm, ps,
                            float(p.polar_weight or 0.0))
        if p.polar_weight is None and pm is not None:
            sample = [features[i] for i in pick]
            v = (raw - mean) @ basis.astype(np.float32)
            v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)
            classic, polar = self._parts(sample, v.astype(np.float32))
            self.model.polar_weight, self.model.weight_evidence = procedure_weight(
                classic, polar, pick, p.weight_lags, p.weight_far)

    def _weight_sample(self, size: int, rng: np.random.Generator) -> np.ndarray:
        """Frames for the PCA, in runs: starts and the frames weight_lags after each, so the same
        VLAD rows also give procedure_weight its pairs a little apart (no second encoding)."""
        p = self.params
        reach = max(p.weight_lags)
        if p.polar_weight is not None or size <= reach + 1:
            return np.sort(rng.choice(size, size=min(p.pca_frames, size), replace=False))
        per = max(1, p.pca_frames // (len(p.weight_lags) + 1))
        starts = rng.choice(size - reach, size=min(per, size - reach), replace=False)
        return np.unique(np.concatenate([starts] + [starts + lag for lag in p.weight_lags]))

    def _parts(self, features: list[LocalFeatures], v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The unit VLAD + thumbnail part and the unit ring-spectrum part of `features` (v: their
        projected, unit VLAD rows)."""
        w = self.params.thumb_weight
        t = np.stack([f.thumb.astype(np.float32) for f in features])
        classic = np.hstack([np.sqrt(1 - w) * v, np.sqrt(w) * t])
        classic /= np.maximum(np.linalg.norm(classic, axis=1, keepdims=True), 1e-9)
        z = (np.stack([f.polar for f in features]).astype(np.float32) - self.model.polar_mean) / self.model.polar_std
        z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-9)
        return classic, z

    @staticmethod
    def _vlad(features: list[LocalFeatures], centers: np.ndarray, frames_per_block: int = 128) -> np.ndarray:
        """VLAD rows of `features`, `frames_per_block` frames at a time: every step works frame by frame
        (the word of each descriptor, the residual sums of its frame, the normalisations of its row), so
        the blocks give the same rows, without float32 copies of all the frames' descriptors at once
        (the fit's 1,500 frames took ~0.25 GB in those)."""
        k = centers.shape[0]
        out = np.empty((len(features), k * 128), np.float32)
        for s in range(0, len(features), frames_per_block):
            out[s:s + frames_per_block] = ClassicalDescriptor._vlad_block(features[s:s + frames_per_block], centers)
        return out

    @staticmethod
    def _vlad_block(features: list[LocalFeatures], centers: np.ndarray) -> np.ndarray:
        k = centers.shape[0]
        counts = np.array([f.sift.shape[0] for f in features])
        out = np.zeros((len(features) * k, 128), np.float32)
        if counts.sum():
            x = np.concatenate([f.sift for f in features]).astype(np.float32) / 255.0
            owner = np.repeat(np.arange(len(features)), counts)
            d = (x * x).sum(1)[:, None] - 2 * x @ centers.T + (centers * centers).sum(1)[None, :]
            word = d.argmin(axis=1)
            # residual sums per (frame, word) as a sparse one-hot product: the same sums in the same
            # order as np.add.at, ten times faster (np.add.at was half of the encoding time)
            slot = owner * k + word
            assign = sparse.csr_matrix((np.ones(slot.size, np.float32), (slot, np.arange(slot.size))),
                                       shape=(out.shape[0], slot.size))
            out = np.ascontiguousarray(assign @ (x - centers[word]), dtype=np.float32)
        out = out.reshape(len(features), k, 128)
        out /= np.maximum(np.linalg.norm(out, axis=2, keepdims=True), 1e-9)   # intra-normalisation
        out = out.reshape(len(features), k * 128)
        out = np.sign(out) * np.sqrt(np.abs(out))                               # signed square root
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
        return out

    def encode(self, features: list[LocalFeatures], batch: int = 512) -> np.ndarray:
        if self.model is None:
            raise RuntimeError("the classical descriptor has no codebook yet: call fit() on this procedure")
        w = self.params.thumb_weight
        pw = self.model.polar_weight
        out: np.ndarray | None = None     # filled batch by batch: no list of batches to stack at the end
        for s in range(0, len(features), batch):
            part = features[s:s + batch]
            v = (self._vlad(part, self.model.centers) - self.model.pca_mean) @ self.model.pca_basis
            v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)
            if pw > 0 and self.model.polar_mean is not None:
                classic, z = self._parts(part, v)
                classic = np.hstack([np.sqrt(1 - pw) * classic, np.sqrt(pw) * z])
            else:
                t = np.stack([f.thumb.astype(np.float32) for f in part])
                classic = np.hstack([np.sqrt(1 - w) * v, np.sqrt(w) * t])
            if out is None:
                out = np.empty((len(features), classic.shape[1]), np.float32)
            out[s:s + len(part)] = classic
        if out is None:
            return np.zeros((0, self.model.pca_basis.shape[1]), np.float32)
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
        return out

    def describe(self, frames: list[np.ndarray], mask: np.ndarray | None = None) -> np.ndarray:
        """Learns the codebook on these frames when none is fitted yet (the procedure is its own corpus)."""
        feats = [self.extract(f, mask) for f in frames]
        if self.model is None:
            self.fit(feats)
        return self.encode(feats)

    def info(self) -> dict[str, Any]:
        out = super().info()
        out["params"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.params).items()}
        if self.model is not None:
            out["learnt"] = {"polar_weight": round(self.model.polar_weight, 4),
                             "weight_evidence": self.model.weight_evidence}
        return out

    def state(self) -> dict[str, np.ndarray]:
        if self.model is None:
            return {}
        out = {"centers": self.model.centers, "pca_mean": self.model.pca_mean, "pca_basis": self.model.pca_basis}
        if self.model.polar_mean is not None:
            out.update(polar_mean=self.model.polar_mean, polar_std=self.model.polar_std)
        out["polar_weight"] = np.asarray(self.model.polar_weight, np.float64)
        return out

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        self.model = _Model(np.asarray(state["centers"]), np.asarray(state["pca_mean"]),
                            np.asarray(state["pca_basis"]),
                            np.asarray(state["polar_mean"]) if "polar_mean" in state else None,
                            np.asarray(state["polar_std"]) if "polar_std" in state else None,
                            # a state from before the weight was learnt: version 2's fixed 0.85
                            float(state["polar_weight"]) if "polar_weight" in state else
                            (0.85 if "polar_mean" in state else 0.0))


def procedure_weight(classic: np.ndarray, polar: np.ndarray, rows: np.ndarray, lags: tuple[int, ...],
                     far: int, far_pairs: int = 6000) -> tuple[float, dict[str, float]]:
    """The ring spectrum's share of the cosine, from the procedure itself: rows (increasing registry
    indices) hold both parts' unit vectors. For each part, its separation a = mean over lags of
    (median similarity of frames lag apart - median similarity of frames > far apart) / variance of
    the latter: Fisher's weight for a cue of that mean gap and spread, frames a little apart standing
    in for 'the same place' and frames far apart for 'other places' (re-passes are a small share of
    them). The share is a_polar / (a_classic + a_polar); 0.5 when the procedure is too short to say."""
    pos = {int(r): k for k, r in enumerate(rows)}
    far = min(far, max(int(rows[-1]) // 3, 1)) if rows.size else far
    evidence: dict[str, float] = {}
    seps = []
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, max(rows.size, 1), (2, far_pairs))
    keep = np.abs(rows[i] - rows[j]) > far if rows.size else np.zeros(0, bool)
    i, j = i[keep], j[keep]
    for name, part in (("classic", classic), ("polar", polar)):
        near = []
        for lag in lags:
            pairs = [(k, pos[int(r) + lag]) for k, r in enumerate(rows) if int(r) + lag in pos]
            if len(pairs) >= 8:
                a, b = np.array(pairs).T
                near.append(float(np.median(np.einsum("ij,ij->i", part[a], part[b]))))
        if not near or i.size < 20:
            return 0.5, {"reason": "too few frames to compare"}
        sims = np.einsum("ij,ij->i", part[i], part[j])
        mu0, var = float(np.median(sims)), float(sims.var()) + 1e-6
        sep = max(0.0, float(np.mean([(m - mu0) / var for m in near])))
        evidence.update({f"{name}_near": round(float(np.mean(near)), 4), f"{name}_far": round(mu0, 4),
                         f"{name}_far_sd": round(var ** 0.5, 4), f"{name}_separation": round(sep, 3)})
        seps.append(sep)
    total = seps[0] + seps[1]
    return (0.5 if total <= 0 else seps[1] / total), evidence


__all__ = ["ClassicalDescriptor", "ClassicalParams", "LocalFeatures", "flatten_illumination", "procedure_weight"]
