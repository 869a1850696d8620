"""Camera intrinsics when the video does not come with a calibration.

Assumption (stated in docs/local3d-format.md): a pinhole with a 90 degree horizontal field of view,
square pixels and the principal point at the image centre. Colonoscopes see 140-170 degrees through
strong barrel distortion; a pinhole cannot represent that, but the undistorted central part of such
optics (e.g. C3VD's calibrated Olympus CF-HQ190L: fx ~ 0.57 * width) is close to 80-90 degrees, and
local 3D is read as relative shape around a lesion that sits near the centre of view."""

from __future__ import annotations

import math

import numpy as np

DEFAULT_HFOV_DEG = 90.0


def default_intrinsics(width: int, height: int, hfov_deg: float = DEFAULT_HFOV_DEG) -> np.ndarray:
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def intrinsics_from(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def scale_intrinsics(K: np.ndarray, scale: float) -> np.ndarray:
    """K of the same camera after resizing the image by `scale` (pixel centres kept aligned)."""
    K2 = np.array(K, dtype=np.float64, copy=True)
    K2[0, 0] *= scale
    K2[1, 1] *= scale
    K2[0, 2] = (K[0, 2] + 0.5) * scale - 0.5
    K2[1, 2] = (K[1, 2] + 0.5) * scale - 0.5
    return K2
