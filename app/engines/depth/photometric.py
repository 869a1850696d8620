"""Single-frame depth from the endoscope's own light (shape from shading with a near point light).

In an endoscope the light sits at the optical centre, so the radiance of a Lambertian surface point
at distance r is I = albedo * cos(phi) / r^2 (Okatani & Deguchi, CVIU 1997; Batlle, Montiel & Tardos,
IROS 2022; LightDepth, ICCV 2023), seen through the camera response (gamma) and the lens and light
fall-off towards the image border (vignetting). Inverting it gives r up to the unknown albedo * power
constant: a relative depth map. phi (incidence angle) comes from the normals of the current estimate,
refined by a damped fixed-point iteration. Thin dark vessels (albedo, not distance) are removed by a
grey closing and specular highlights (not Lambertian) are inpainted before inversion."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PhotometricParams:
    gamma: float = 2.2  # display gamma of the video: linear radiance = value ** gamma
    vignetting_power: float = 2.0  # combined lens/light fall-off modelled as cos(ray angle) ** power
    # Red carries the least vessel (haemoglobin) contrast on mucosa, so it leads the luminance mix.
    channel_weights: tuple[float, float, float] = (0.6, 0.3, 0.1)
    specular_level: float = 0.94  # any channel above this (0..1) with low saturation = highlight
    dark_level: float = 0.004  # linear intensity under which the pixel is noise (lumen, outside FOV)
    vessel_close_px: int = 7  # closing kernel (px at working width 320) that removes thin dark vessels
    shading_iterations: int = 4
    min_cos: float = 0.2  # grazing walls: cap the incidence correction so noise cannot explode r
    smooth_sigma_px: float = 1.5
    max_depth_ratio: float = 12.0  # clip depth at this multiple of the frame's median

    def as_dict(self) -> dict:
        return asdict(self)


def ray_grid(K: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised image coordinates x, y and the ray norm sqrt(x^2 + y^2 + 1) per pixel."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return x, y, np.sqrt(x * x + y * y + 1.0)


def specular_mask(rgb01: np.ndarray, level: float) -> np.ndarray:
    mx = rgb01.max(axis=2)
    mn = rgb01.min(axis=2)
    sat = (mx - mn) / np.maximum(mx, 1e-6)
    spec = (mx > level) & (sat < 0.35)
    return cv2.dilate(spec.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)


def field_of_view(rgb: np.ndarray) -> np.ndarray:
    """Pixels inside the scope's field of view: the black border (octagon) stays out."""
    mx = rgb.max(axis=2)
    inside = (mx > 8).astype(np.uint8)
    inside = cv2.morphologyEx(inside, cv2.MORPH_CLOSE, np.ones((9, 9), np.uint8))
    return cv2.erode(inside, np.ones((5, 5), np.uint8)).astype(bool)


def _normals_cos(z: np.ndarray, x: np.ndarray, y: np.ndarray, norm: np.ndarray, K: np.ndarray) -> np.ndarray:
    """|cos| of the angle between surface normal and line of sight, from the depth gradient.

    For P = z (x, y, 1): dP/du x dP/dv is parallel to n = (-fx z_u, -fy z_v, fx x z_u + fy y z_v + z),
    and n . (x, y, 1) = z, so cos = z / (|n| |(x, y, 1)|) without building 3-vectors per pixel."""
    zv, zu = np.gradient(z)
    fx, fy = K[0, 0], K[1, 1]
    n0 = -fx * zu
    n1 = -fy * zv
    n2 = fx * x * zu + fy * y * zv + z
    return np.abs(z) / (np.sqrt(n0 * n0 + n1 * n1 + n2 * n2) * norm + 1e-12)


def photometric_depth(rgb: np.ndarray, K: np.ndarray, params: PhotometricParams = PhotometricParams(),
                      fov: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(z, confidence) for one RGB uint8 frame with intrinsics K (of this resolution).

    z is depth along the optical axis, relative, median 1 over confident pixels."""
    h, w = rgb.shape[:2]
    img = rgb.astype(np.float32) / 255.0
    if fov is None:
        fov = field_of_view(rgb)
    spec = specular_mask(img, params.specular_level)
    lum = img @ np.asarray(params.channel_weights, dtype=np.float32)
    k = max(3, int(round(params.vessel_close_px * w / 320)) | 1)
    lum = cv2.morphologyEx(lum, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    if spec.any():
        lum = cv2.inpaint(lum, spec.astype(np.uint8), 5, cv2.INPAINT_TELEA)
    lin = np.power(np.clip(lum, 0.0, 1.0), params.gamma)
    x, y, norm = ray_grid(K, h, w)
    E = lin / np.power(1.0 / norm, params.vignetting_power)
    E = np.maximum(E, params.dark_level)
    r = 1.0 / np.sqrt(E)
    for _ in range(params.shading_iterations):
        z = r / norm
        cos = _normals_cos(cv2.GaussianBlur(z, (0, 0), 2.0), x, y, norm, K)
        cos = cv2.GaussianBlur(np.clip(cos, params.min_cos, 1.0), (0, 0), 2.0)
        r_new = np.sqrt(cos / E)
        r = np.sqrt(r * r_new)  # damped: the fixed point oscillates without it
    z = r / norm
    if params.smooth_sigma_px > 0:
        z = np.exp(cv2.GaussianBlur(np.log(z), (0, 0), params.smooth_sigma_px * w / 320))
    bright = np.clip((lin - params.dark_level) / (6 * params.dark_level), 0.0, 1.0)
    conf = (bright * fov * ~spec).astype(np.float32)
    good = conf > 0.5
    med = float(np.median(z[good])) if good.sum() > 16 else float(np.median(z))
    z = np.minimum(z / med, params.max_depth_ratio).astype(np.float32)
    return z, conf
