"""The scope's path: insertion to the cecum with short pull-backs, then a slower withdrawal with
re-passes (push in again over places already seen), pauses and bursts of fast motion.

The camera always looks deeper (toward the cecum), on insertion and on withdrawal alike, as a real
colonoscope does; so a revisited place is seen from about the same side.

The moves have relative durations and are stretched over the frames given, so the speed per frame is
set by the colon's length: realistic_length_mm sizes the colon for a withdrawal speed (SynthConfig.speed
"realistic"); the "fast" preset keeps the original sizing, from before the realistic speed."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .anatomy import Colon, _layout, _smooth_noise, cap_radius
from .config import SynthConfig


@dataclass
class CameraPath:
    s: np.ndarray          # (N,) arc length of the camera's place, mm
    phase: np.ndarray      # (N,) "insertion" | "withdrawal" | "repass"
    fast: np.ndarray       # (N,) bool: fast motion
    poses: np.ndarray      # (N, 4, 4) camera-to-world, OpenCV axes (x right, y down, z forward)
    insertion_end: int     # first frame at the deepest point


def _moves(rng, start: float, end: float, forward: bool, scale: float, withdrawal: bool):
    """Key positions with relative durations and a kind."""
    keys = []
    pos = start
    sign = 1 if forward else -1
    while (pos < end) if forward else (pos > end):
        r = rng.uniform()
        if r < 0.12:
            keys.append((pos, rng.uniform(0.6, 2.0) * (2.0 if withdrawal else 1.0), "pause"))
            continue
        dist = rng.uniform(15, 70) * scale
        if r < 0.24:
            speed, kind = 4.0, "fast"
        else:
            speed, kind = 1.0, "normal"
        nxt = pos + sign * dist
        nxt = min(nxt, end) if forward else max(nxt, end)
        keys.append((nxt, abs(nxt - pos) / (speed * 40 * scale), kind))
        pos = nxt
        if rng.uniform() < (0.28 if withdrawal else 0.18) and ((pos < end) if forward else (pos > end)):
            # Back-and-forth: against the main direction, then over the same stretch again.
            back = rng.uniform(15, 45) * scale if withdrawal else rng.uniform(5, 20) * scale
            back_to = float(np.clip(pos - sign * back, min(start, end), max(start, end)))
            back = abs(back_to - pos)
            keys.append((back_to, back / (40 * scale), "repass" if withdrawal else "pullback"))
            keys.append((pos, back / (40 * scale), "return"))
    return keys


def _track(rng: np.random.Generator, frames: int, insertion_share: float, L: float,
           cap_r: float) -> tuple[np.ndarray, np.ndarray]:
    """Arc length and kind of move per frame: build_path's first draws, also used on their own to
    size a colon for a camera speed (realistic_length_mm)."""
    scale = float(np.clip(L / 1500.0, 0.15, 1.0))
    s_start = min(6.0, 0.03 * L)
    s_end = L - 0.9 * cap_r - 4.0
    ins = _moves(rng, s_start, s_end, True, scale, False)
    wd = _moves(rng, s_end, s_start, False, scale, True)
    n_ins = max(2, int(round(frames * insertion_share)))
    n_wd = max(2, frames - n_ins)
    s_ins, k_ins = _sample(s_start, ins, n_ins)
    s_wd, k_wd = _sample(s_end, wd, n_wd + 1)
    s = np.concatenate([s_ins, s_wd[1:]])[:frames]
    kinds = np.concatenate([k_ins, k_wd[1:]])[:frames]
    return s, kinds


def withdrawal_steps(s: np.ndarray) -> np.ndarray:
    """|arc length change| from each frame to the next after the deepest point, mm: the camera's
    travel per frame during withdrawal (re-passes and pauses included)."""
    s = np.asarray(s, np.float64)
    ins_end = int(np.argmax(s >= s.max() - 1e-6))
    return np.abs(np.diff(s))[ins_end:]


# Withdrawal travel (re-passes included) per mm of colon, measured over 24 seeds; only the starting
# point of the search in realistic_length_mm, which measures each candidate length itself.
_TRAVEL_L = np.array([40.0, 60.0, 100.0, 160.0, 300.0, 500.0, 1000.0, 1500.0])
_TRAVEL_RATIO = np.array([0.90, 1.00, 1.07, 1.19, 1.25, 1.32, 1.36, 1.38])


@lru_cache(maxsize=256)
def realistic_length_mm(seed: int, frames: int, insertion_share: float, ring_spacing_mm: float,
                        mm_per_frame: float, min_mm: float, max_mm: float) -> float:
    """The colon length (a whole number of rings, within [min_mm, max_mm]) whose camera path
    withdraws at a mean of mm_per_frame per frame, as close as this seed's path allows.

    Travel grows with the colon's length but not smoothly (the moves are random draws), so the
    candidates around the expected length are measured and the closest is taken. A clip too short
    for min_mm at this speed moves faster; one long enough to withdraw max_mm more slowly moves slower."""
    ds = float(ring_spacing_mm)

    def speed(k: int) -> float:
        L = k * ds
        base_r = _layout(np.random.default_rng([seed, 1]), L, ds)[4]
        s, _ = _track(np.random.default_rng([seed, 5]), frames, insertion_share, L, cap_radius(base_r))
        steps = withdrawal_steps(s)
        return float(steps.mean()) if len(steps) else float("inf")   # no withdrawal frames: shortest

    k_lo, k_hi = int(np.ceil(min_mm / ds - 1e-9)), int(np.floor(max_mm / ds + 1e-9))
    if speed(k_lo) >= mm_per_frame:
        return k_lo * ds
    if speed(k_hi) <= mm_per_frame:
        return k_hi * ds
    n_wd = frames - max(2, int(round(frames * insertion_share)))
    travel = mm_per_frame * n_wd
    guess = float(np.interp(travel, _TRAVEL_L * _TRAVEL_RATIO, _TRAVEL_L))
    ks = np.unique(np.clip(np.round(np.linspace(0.8 * guess, 1.2 * guess, 25) / ds), k_lo, k_hi).astype(int))
    errs = [abs(speed(int(k)) - mm_per_frame) for k in ks]
    return int(ks[int(np.argmin(errs))]) * ds


def build_path(cfg: SynthConfig, colon: Colon) -> CameraPath:
    rng = np.random.default_rng([cfg.seed, 5])
    L = colon.length
    cap_r = cap_radius(colon.base_radius)
    s, kinds = _track(rng, cfg.frames, cfg.insertion_share, L, cap_r)
    ins_end = int(np.argmax(s >= s.max() - 1e-6))
    phase = np.where(np.arange(len(s)) <= ins_end, "insertion", "withdrawal").astype("<U10")
    phase[(kinds == "repass") & (np.arange(len(s)) > ins_end)] = "repass"
    speed = np.abs(np.gradient(s))
    fast = (kinds == "fast") & (speed > np.percentile(speed, 60))

    t = np.arange(len(s), dtype=np.float64)
    poses = np.zeros((len(s), 4, 4))
    wander = np.deg2rad(cfg.view_wander_deg)
    nx = _smooth_noise(rng, t, 90.0) * wander
    ny = _smooth_noise(rng, t, 110.0) * wander
    ox = _smooth_noise(rng, t, 140.0)
    oy = _smooth_noise(rng, t, 170.0)
    roll = _smooth_noise(rng, t, 400.0) * np.pi * 0.6
    p, tan, nrm, bin_ = colon.frames_at(s)
    rmin = colon.radius.min(axis=1)
    R = np.interp(np.clip(s / colon.ds, 0, len(colon.s) - 1), np.arange(len(colon.s)), rmin)[:, None]
    pos = p + cfg.lateral_wander * R * (ox[:, None] * nrm + oy[:, None] * bin_) * 0.7
    # Aim at the lumen a little ahead, then stray.
    ahead, _, _, _ = colon.frames_at(np.minimum(s + 25.0, L - 0.5 * cap_r))
    z = _unit(ahead - pos)
    ref = np.cos(roll)[:, None] * nrm + np.sin(roll)[:, None] * bin_
    x = _unit(np.cross(ref, z))
    y = np.cross(z, x)
    z = _unit(z + np.tan(nx)[:, None] * x + np.tan(ny)[:, None] * y)
    x = _unit(np.cross(y, z))
    y = np.cross(z, x)
    poses[:, :3, 0], poses[:, :3, 1], poses[:, :3, 2], poses[:, :3, 3] = x, y, z, pos
    poses[:, 3, 3] = 1.0
    return CameraPath(s=s, phase=phase, fast=fast, poses=poses, insertion_end=ins_end)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _sample(start: float, keys, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n frames along the keyed moves, eased in and out of each key so motion starts and stops smoothly."""
    durs = np.array([max(k[1], 1e-3) for k in keys])
    bounds = np.concatenate([[0.0], np.cumsum(durs)])
    tt = np.linspace(0, bounds[-1], n)
    seg = np.clip(np.searchsorted(bounds, tt, side="right") - 1, 0, len(keys) - 1)
    a = (tt - bounds[seg]) / durs[seg]
    a = a * a * (3 - 2 * a)
    prev = np.array([start] + [k[0] for k in keys[:-1]])
    pos = prev[seg] + (np.array([k[0] for k in keys])[seg] - prev[seg]) * a
    kinds = np.array([k[2] for k in keys])[seg]
    return pos, kinds
