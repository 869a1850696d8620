"""Mucosa albedo as a texture over the wall's (arc length, angle) coordinates.

It is a function of the place on the wall, never of time: the same seed gives the same atlas, so a
revisited place shows the same vessels. Colour drifts per segment and vessel density and calibre vary
along the colon, which keeps places apart."""

from __future__ import annotations

import cv2
import numpy as np

from .anatomy import Colon
from .config import SynthConfig

# Albedo per segment (RGB, linear 0..1): rectum paler, transverse more orange-pink, cecum yellower.
SEGMENT_COLOUR = np.array([
    [0.82, 0.30, 0.27],
    [0.86, 0.26, 0.24],
    [0.86, 0.31, 0.27],
    [0.88, 0.37, 0.29],
    [0.84, 0.33, 0.26],
    [0.82, 0.40, 0.30],
])
VESSEL_COLOUR = np.array([0.50, 0.06, 0.09])


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Smooth noise in about [-1, 1]: a random grid upsampled with cubic interpolation; wraps in x."""
    h, w = shape
    if w == 1:   # a 1D profile along s: no need to upsample a whole plane
        g = rng.standard_normal((max(2, int(np.ceil(h / cell)) + 3), 1)).astype(np.float32)
        return cv2.resize(g, (1, int(round(len(g) * cell))), interpolation=cv2.INTER_CUBIC)[:h, :1]
    gh, gw = max(2, int(np.ceil(h / cell)) + 3), max(2, int(np.ceil(w / cell)))
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    g = np.concatenate([g, g[:, :3]], axis=1)   # wrap so the seam at theta = 2 pi is invisible
    big = cv2.resize(g, (int(round((gw + 3) * cell)), int(round(gh * cell))), interpolation=cv2.INTER_CUBIC)
    return big[:h, :w]


def build_atlas(cfg: SynthConfig, colon: Colon) -> tuple[np.ndarray, float, float]:
    """(atlas float32 (H, W, 3), mm per texel along s, texels per radian)."""
    from .looks import look

    lk = look(cfg.look)
    rng = np.random.default_rng([cfg.seed, 2])
    tex = cfg.texel_mm
    h = int(np.ceil(colon.length / tex)) + 2
    mean_r = float(np.median(colon.base_radius))
    w = int(2 ** np.ceil(np.log2(2 * np.pi * mean_r / tex)))
    w = int(np.clip(w, 256, 2048))
    s_tex = np.arange(h) * tex
    # Segment colours blend over a few cm: a hard step would draw a ring across the lumen.
    from .anatomy import _blend_per_segment

    base = np.stack([_blend_per_segment(SEGMENT_COLOUR[:, c], colon.segment_bounds, s_tex, 30.0)
                     for c in range(3)], axis=1).astype(np.float32)
    # Smooth colour drift along the colon, a few mm to cm scale patches.
    drift = np.stack([_value_noise(rng, (h, 1), 200 / tex)[:, 0] for _ in range(3)], axis=1)
    base = base * (1 + 0.05 * drift)
    if lk.colour != (1.0, 1.0, 1.0):
        base = base * np.asarray(lk.colour, np.float32)
    atlas = np.repeat(base[:, None, :], w, axis=1)
    blotch = (0.6 * _value_noise(rng, (h, w), lk.blotch_mm / tex) + 0.4 * _value_noise(rng, (h, w), 6 / tex))
    atlas *= (1 + lk.blotch * blotch)[..., None]
    grain = _value_noise(rng, (h, w), 1.2 / tex)
    atlas *= (1 + lk.grain * grain)[..., None]
    # Pale patches (lymphoid / mucus tint).
    pale = np.clip(_value_noise(rng, (h, w), 14 / tex) - 0.75, 0, None)[..., None] * lk.pale
    atlas = atlas * (1 - pale) + np.array([0.92, 0.66, 0.60], np.float32) * pale

    vessels = np.zeros((h, w), np.float32)
    _draw_vessels(rng, vessels, colon, tex, w, lk.vessel_density)
    vessels = cv2.GaussianBlur(vessels, (0, 0), 0.6)
    vessels = np.clip(vessels, 0, 1)[..., None]
    vc = lk.vessel_contrast
    atlas = atlas * (1 - vc * vessels) + VESSEL_COLOUR.astype(np.float32) * vc * vessels
    return np.clip(atlas, 0, 1).astype(np.float32), tex, w / (2 * np.pi)


def _draw_vessels(rng, img, colon: Colon, tex: float, w: int, scale: float = 1.0) -> None:
    """Branching random walks. Density and calibre depend on the segment, so places differ."""
    h = img.shape[0]
    density = np.array([1.2, 0.9, 1.0, 0.8, 1.1, 1.3])          # trees per cm^2 scale
    area_cm2 = colon.length * 2 * np.pi * float(np.median(colon.base_radius)) / 100.0
    n_trees = int(area_cm2 * 0.5 * scale)
    for _ in range(n_trees):
        y = rng.uniform(0, h)
        seg = int(colon.segment_at(y * tex))
        if rng.uniform() > density[seg] / 1.3:
            continue
        x = rng.uniform(0, w)
        _walk(rng, img, x, y, rng.uniform(0, 2 * np.pi), thick=rng.uniform(0.6, 2.2) / tex * 0.25,
              length=rng.uniform(15, 60) / tex, depth=0, w=w)


def _walk(rng, img, x, y, ang, thick, length, depth, w) -> None:
    """One vessel: a smooth random walk (curvature noise integrated), drawn anti-aliased, with branches."""
    step = 3.0
    n = max(2, int(length / step))
    angs = ang + np.cumsum(rng.normal(0, 0.16, n))
    xs = x + np.concatenate([[0.0], np.cumsum(step * np.cos(angs))])
    ys = y + np.concatenate([[0.0], np.cumsum(step * np.sin(angs))])
    arr = np.stack([xs, ys], 1)
    t = max(1, int(round(thick)))
    inten = (0.35 + 0.5 * rng.uniform()) * (0.8 ** depth)
    for shift in (0, -w, w):  # wrap across the seam
        p = arr.copy()
        p[:, 0] += shift
        cv2.polylines(img, [np.round(p * 4).astype(np.int32)], False, inten, t, cv2.LINE_AA, 2)
    if depth < 3:
        for k in np.nonzero(rng.uniform(size=n) < 0.05)[0]:
            _walk(rng, img, xs[k + 1], ys[k + 1], angs[k] + rng.choice([-1, 1]) * rng.uniform(0.4, 1.2),
                  thick * 0.7, length * 0.5, depth + 1, w)
