"""The server's frame JPEGs. A frame at source size is encoded from the decoder's own YUV 4:2:0 planes
(libjpeg-turbo through simplejpeg): JPEG stores YCbCr 4:2:0 itself, so the detour through BGR (a
colour conversion out, and libjpeg's conversion and chroma subsampling back in) is skipped; at
1240x1080 that is 5.8 -> 1.5 ms of CPU a frame inside Layer 1's decode. Scaled frames are BGR arrays
(OpenCV's encoder)."""

from __future__ import annotations

import cv2
import numpy as np
import simplejpeg

from app.pipeline.video import YuvPlanes

JPEG_QUALITY = 88

# JFIF's YCbCr is full range; a video's is studio range (Y 16-235, Cb/Cr 16-240), stretched here.
_STUDIO_Y = np.clip(np.round((np.arange(256) - 16) * 255 / 219), 0, 255).astype(np.uint8)
_STUDIO_C = np.clip(np.round((np.arange(256) - 128) * 255 / 224 + 128), 0, 255).astype(np.uint8)


def planes_jpeg(planes: YuvPlanes, quality: int = JPEG_QUALITY) -> bytes:
    """JPEG of a frame's YUV 4:2:0 planes (BT.601, as JFIF and the server's RGB frames assume)."""
    if planes.full_range:
        y, u, v = (np.ascontiguousarray(p) for p in (planes.y, planes.u, planes.v))
    else:
        y, u, v = cv2.LUT(planes.y, _STUDIO_Y), cv2.LUT(planes.u, _STUDIO_C), cv2.LUT(planes.v, _STUDIO_C)
    return simplejpeg.encode_jpeg_yuv_planes(y, u, v, quality=quality)


def bgr_jpeg(bgr: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return data.tobytes()
