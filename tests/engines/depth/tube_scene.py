"""A tiny ray-cast colon for depth tests: a textured cylinder with a bump (the lesion), seen by a
pinhole camera that moves along it with a point light at the optical centre. Exact depth comes
from the same ray intersection that shades the pixel, so the truth is the truth of the image."""

from __future__ import annotations

import numpy as np


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def render_tube(n_frames: int = 12, size: tuple[int, int] = (200, 160), radius: float = 20.0,
                step: float = 1.2, seed: int = 0, gamma: float = 2.2, vignetting: float = 2.0):
    """frames (list RGB uint8), depths (list (H, W) mm, 0 = none), K, poses (cam->world 4x4), mask list."""
    rng = np.random.default_rng(seed)
    w, h = size
    f = w / 2.0
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays_c = np.stack([(u - K[0, 2]) / f, (v - K[1, 2]) / f, np.ones_like(u, float)], -1)
    norm = np.linalg.norm(rays_c, axis=-1)
    phase = rng.uniform(0, 2 * np.pi, 6)
    freqs = np.stack([rng.uniform(-2.5, 2.5, 24), rng.uniform(-2.5, 2.5, 24), rng.uniform(0, 6.3, 24)], 1)
    frames, depths, poses, masks = [], [], [], []
    bump_c = np.array([0.0, radius, 60.0])  # lesion centre on the wall (y = +radius: below camera)
    for i in range(n_frames):
        # Camera looks along +z, tilted towards the lower wall so the wall fills the view.
        Rcw = _rot("x", -0.55 + 0.02 * np.sin(i)) @ _rot("y", 0.03 * np.cos(0.7 * i))
        cpos = np.array([1.5 * np.sin(0.3 * i), -3.0 + 0.5 * np.cos(0.4 * i), 20.0 + step * i])
        d = rays_c @ Rcw.T
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        # Ray-cylinder (axis z) intersection, far root (camera is inside).
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = 2 * (cpos[0] * d[..., 0] + cpos[1] * d[..., 1])
        c = cpos[0] ** 2 + cpos[1] ** 2 - radius ** 2
        t = (-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0))) / np.maximum(2 * a, 1e-9)
        P = cpos + t[..., None] * d
        n = -np.stack([P[..., 0], P[..., 1], np.zeros_like(t)], -1) / radius
        # A smooth dome (the lesion) pushes the wall inwards.
        dist = np.linalg.norm(P - bump_c, axis=-1)
        bump = 4.0 * np.exp(-(dist / 5.0) ** 2)
        P = P + bump[..., None] * n
        t = np.linalg.norm(P - cpos, axis=-1)
        # Normal of the bumped surface, approximated from the height gradient along the wall.
        g = (-2 * dist / 25.0) * bump
        radial_dir = (P - bump_c) / np.maximum(dist[..., None], 1e-9)
        n = n - 0.5 * g[..., None] * radial_dir
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        cos = np.clip((n * -d).sum(-1), 0, 1)
        ang = np.arctan2(P[..., 1], P[..., 0])
        tex = (0.8 + 0.1 * np.sin(3 * ang + phase[0]) * np.sin(0.3 * P[..., 2] + phase[1])
               + 0.06 * np.sin(17 * ang + 0.9 * P[..., 2] + phase[2])
               + 0.05 * np.sin(29 * ang - 1.3 * P[..., 2] + phase[3]))
        # Fine mucosal texture (random sinusoids in wall coordinates) gives features to match.
        for k in range(24):
            fa, fz, ph = freqs[k]
            tex = tex + 0.012 * np.sin(fa * radius * ang + fz * P[..., 2] + ph)
        vessel = np.exp(-((np.sin(5 * ang + 0.2 * P[..., 2] + phase[4])) / 0.06) ** 2)
        alb = tex * (1 - 0.35 * vessel)
        albedo = np.stack([alb * 0.95, alb * 0.55 * (1 - 0.3 * vessel), alb * 0.45], -1)
        albedo[bump > 0.5] *= np.array([1.0, 0.85, 0.8])
        rad = 500.0 * albedo * cos[..., None] / t[..., None] ** 2
        rad *= (1.0 / norm[..., None]) ** vignetting
        img = np.clip(rad, 0, 1) ** (1 / gamma)
        frames.append((img * 255 + rng.normal(0, 0.8, img.shape)).clip(0, 255).astype(np.uint8))
        zc = t * (d @ Rcw)[..., 2]
        depths.append(zc.astype(np.float32))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rcw, cpos
        poses.append(T)
        masks.append(bump > 0.8)
    return frames, depths, K, poses, masks


def octagon_mask(width: int, height: int, corner: float = 0.3) -> np.ndarray:
    """An endoscope's octagonal field of view: the frame with its corners cut (True = in the view)."""
    import cv2

    c = corner * min(width, height)
    w, h = width - 1, height - 1
    pts = np.array([[c, 0], [w - c, 0], [w, c], [w, h - c], [w - c, h], [c, h], [0, h - c], [0, c]])
    m = np.zeros((height, width), np.uint8)
    cv2.fillConvexPoly(m, np.round(pts).astype(np.int32), 1)
    return m.astype(bool)


def with_scope_border(frames: list[np.ndarray], mask: np.ndarray, seed: int = 0) -> list[np.ndarray]:
    """The frames as a scope shows them: near-black (noisy, 0-5) outside the field of view `mask`."""
    rng = np.random.default_rng(seed)
    out = []
    for f in frames:
        g = f.copy()
        g[~mask] = rng.integers(0, 6, (int((~mask).sum()), 3), dtype=np.uint8)
        out.append(g)
    return out
