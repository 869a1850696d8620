"""Degradations of real footage on some frames: motion blur, washing fluid, bubbles.
They change the colour image only; depth and boxes stay the geometry's truth."""

from __future__ import annotations

import cv2
import numpy as np


def degradations_for(world, i: int) -> tuple[str, ...]:
    """Which degradations frame i carries; a fixed function of (seed, frame), stable over runs."""
    cfg = world.cfg
    path = world.path
    kinds = []
    # Episodes of a few frames, not single flickers: decide per block of 8 frames.
    blk = i // 8
    r = np.random.default_rng([cfg.seed, 6, blk]).uniform(size=3)
    if path.fast[i] or r[0] < cfg.blur_share * 0.5:
        kinds.append("blur")
    if r[1] < cfg.fluid_share:
        kinds.append("fluid")
    if r[2] < cfg.bubbles_share:
        kinds.append("bubbles")
    return tuple(kinds)


def degrade(world, i: int, rgb: np.ndarray, kinds: tuple[str, ...]) -> np.ndarray:
    W, H = world.size
    sc = W / 256.0
    rng = np.random.default_rng([world.cfg.seed, 7, i])
    blk_rng = np.random.default_rng([world.cfg.seed, 8, i // 8])
    out = rgb
    if "blur" in kinds:
        length = max(3, int(round(blk_rng.uniform(4, 14) * sc)))
        ang = blk_rng.uniform(0, np.pi)
        k = np.zeros((length, length), np.float32)
        c = (length - 1) / 2
        cv2.line(k, (int(round(c - c * np.cos(ang))), int(round(c - c * np.sin(ang)))),
                 (int(round(c + c * np.cos(ang))), int(round(c + c * np.sin(ang)))), 1.0, 1)
        k /= k.sum()
        out = cv2.filter2D(out, -1, k, borderType=cv2.BORDER_REFLECT)
    if "fluid" in kinds:
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        ph = rng.uniform(0, 2 * np.pi, 2)
        amp = 3.0 * sc
        mx = xx + amp * np.sin(yy / (9 * sc) + ph[0])
        my = yy + amp * np.cos(xx / (11 * sc) + ph[1])
        out = cv2.remap(out, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REFLECT)
        cx, cy = blk_rng.uniform(0.2, 0.8) * W, blk_rng.uniform(0.2, 0.8) * H
        rr = blk_rng.uniform(0.25, 0.6) * min(W, H)
        alpha = np.exp(-(((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * rr ** 2))) * 0.3
        water = np.array([0.80, 0.86, 0.88], np.float32)
        out = out * (1 - alpha[..., None]) + water * alpha[..., None]
    if "bubbles" in kinds:
        out = out.copy()
        n = int(blk_rng.integers(4, 18))
        centres = blk_rng.uniform(0.1, 0.9, (n, 2)) * [W, H]
        radii = blk_rng.uniform(2, 14, n) * sc
        jitter = rng.normal(0, 0.6 * sc, (n, 2))    # bubbles drift a little frame to frame
        layer = np.zeros((H, W), np.float32)
        rim = np.zeros((H, W), np.float32)
        for (x, y), r, j in zip(centres, radii, jitter, strict=True):
            p = (int(round((x + j[0]) * 4)), int(round((y + j[1]) * 4)))
            cv2.circle(layer, p, int(round(r * 4)), 0.12, -1, cv2.LINE_AA, 2)
            cv2.circle(rim, p, int(round(r * 4)), 0.6, max(1, int(r / 6)), cv2.LINE_AA, 2)
            hp = (int(round((x + j[0] - 0.35 * r) * 4)), int(round((y + j[1] - 0.35 * r) * 4)))
            cv2.circle(rim, hp, max(2, int(round(r * 0.9))), 0.9, -1, cv2.LINE_AA, 2)
        a = np.clip(layer + rim, 0, 0.95)[..., None]
        out = out * (1 - a) + np.array([0.95, 0.95, 0.97], np.float32) * a
    return np.clip(out, 0, 1).astype(np.float32)
