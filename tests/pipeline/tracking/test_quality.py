from __future__ import annotations

import cv2
import numpy as np

from app.pipeline.tracking.quality import (
    FrameStats,
    QualityParams,
    frame_stats,
    quality_flags,
    representative_frame,
)


def _textured(seed=0, blur=0):
    img = np.random.default_rng(seed).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    return cv2.GaussianBlur(img, (0, 0), blur) if blur else img


def test_frame_stats_measure_sharpness_specular_and_centre():
    box = (40, 30, 120, 90)
    sharp = frame_stats(0, _textured(), box, None)
    blurred = frame_stats(1, _textured(blur=4), box, None)
    assert sharp.sharpness > 10 * blurred.sharpness
    white = frame_stats(2, np.full((120, 160, 3), 250, np.uint8), box, None)
    assert white.specular == 1.0 and sharp.specular < 0.1
    assert sharp.centredness > 0.95
    assert frame_stats(3, _textured(), (0, 0, 20, 20), None).centredness < 0.3


def _stats(sharp, spec, areas):
    return [FrameStats(i, s, p, a, 1.0) for i, (s, p, a) in enumerate(zip(sharp, spec, areas, strict=True))]


def test_flags_follow_the_recorded_constants():
    clean = quality_flags(_stats([100] * 10, [0.01] * 10, [400] * 10))
    assert clean["flags"] == [] and clean["local3d"] is None
    assert clean["params"] == QualityParams().__dict__
    blurry = quality_flags(_stats([5] * 10, [0.01] * 10, [400] * 10))
    assert blurry["flags"] == ["blur"]
    washed = quality_flags(_stats([100] * 10, [0.5] * 10, [400] * 10))
    assert washed["flags"] == ["washing"]
    jumpy = quality_flags(_stats([100] * 10, [0.0] * 10, [400, 900] * 5))
    assert jumpy["flags"] == ["drift"] and jumpy["drift"]["area_discontinuities"] == 9
    relaxed = quality_flags(_stats([5] * 10, [0.0] * 10, [400] * 10), QualityParams(blur_min_sharpness=1))
    assert relaxed["flags"] == []
    assert quality_flags([])["blur"] is None


def test_representative_is_sharp_centred_and_stable():
    stats = _stats([10, 50, 90, 80, 300], [0] * 5, [400, 400, 400, 400, 1200])
    # frame 4 is sharpest but its mask jumped (so frame 3 borders a jump); frame 2 is the sharpest stable one
    assert representative_frame(stats) == 2
    stats[2].centredness = 0.0
    assert representative_frame(stats) == 1
    assert representative_frame([]) is None
