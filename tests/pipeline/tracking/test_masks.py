from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.pipeline.tracking.masks import mask_to_png, rle_area, rle_decode, rle_encode


@pytest.mark.parametrize("shape", [(1, 1), (5, 7), (48, 64)])
def test_round_trip_random_masks(shape):
    rng = np.random.default_rng(1)
    for density in (0.0, 0.3, 1.0):
        m = rng.random(shape) < density
        rle = json.loads(json.dumps(rle_encode(m)))
        assert np.array_equal(rle_decode(rle), m)
        assert rle_area(rle) == int(m.sum())


def test_coco_convention_column_major_starting_with_zeros():
    m = np.array([[0, 1], [1, 1]], bool)  # column-major: 0, 1, 1, 1
    assert rle_encode(m) == {"size": [2, 2], "counts": [1, 3]}
    assert rle_encode(np.ones((2, 2), bool))["counts"] == [0, 4]


def test_bad_rle_is_refused():
    with pytest.raises(ValueError, match="sum"):
        rle_decode({"size": [2, 2], "counts": [1, 2]})
    with pytest.raises(ValueError):
        rle_decode({"counts": [4]})
    with pytest.raises(ValueError, match="2-D"):
        rle_encode(np.zeros((2, 2, 2), bool))


def test_png_overlay_is_transparent_off_the_mask_and_scaled():
    m = np.zeros((20, 30), bool)
    m[5:15, 10:20] = True
    png = mask_to_png(m, size=(60, 40))
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == (40, 60, 4)
    assert img[0, 0, 3] == 0 and img[20, 30, 3] > 0 and img[10, 20, 3] == 255  # outline opaque
