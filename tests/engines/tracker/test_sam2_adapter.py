"""The SAM 2 adapter's loading and prompt/propagation path, on a randomly initialised tiny model
(its masks mean nothing; what is tested is the plumbing: JPEG chunks, reverse runs, presence ends).
Skipped when the optional sam2 package (and torch) cannot be imported."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engines.tracker.sam2_adapter import SAM2Tracker


def test_unavailable_without_checkpoint_says_why(tmp_path):
    ok, why = SAM2Tracker.is_available()
    if not ok:
        assert "not installed" in why
        return
    with pytest.raises(RuntimeError, match="no checkpoint"):
        SAM2Tracker(checkpoint=None)
    with pytest.raises(RuntimeError, match="not a file"):
        SAM2Tracker(checkpoint=tmp_path / "missing.pt")


@pytest.fixture(scope="module")
def random_sam2():
    pytest.importorskip("torch")
    pytest.importorskip("sam2")
    # image_size 128 keeps the untrained model fast on CPU; the code path is the real one.
    return SAM2Tracker(allow_random_init=True, device="cpu", chunk=3, min_object_score=-math.inf,
                       mask_threshold=-math.inf,
                       hydra_overrides=["++model.image_size=128"])


def _frames(n=5):
    rng = np.random.default_rng(0)
    return [rng.integers(0, 255, (64, 96, 3), dtype=np.uint8) for _ in range(n)]


@pytest.mark.slow  # ~25 s on 2 busy cores: the untrained model is still 39M parameters
def test_random_model_propagates_box_prompt_both_ways_over_chunks(random_sam2):
    frames = _frames(4)
    for direction in ("forward", "backward"):
        out = random_sam2.propagate(frames, (20, 10, 60, 50), direction)
        assert len(out) == 4  # one result per frame across two chunks (3, then seed + 1)
        assert out[0].box == (20, 10, 60, 50)
        assert all(o.mask is None or o.mask.shape == (64, 96) for o in out)
        assert all(0.0 <= o.score <= 1.0 for o in out)
    assert random_sam2.info()["checkpoint"] is None and random_sam2.work_width == 512


def test_masklet_ends_when_object_score_says_absent(random_sam2):
    random_sam2.min_object_score = math.inf  # nothing counts as present
    try:
        out = random_sam2.propagate(_frames(3), (20, 10, 60, 50), "forward")
    finally:
        random_sam2.min_object_score = -math.inf
    assert len(out) == 2 and not out[0].lost and out[1].lost and out[1].reason == "object_absent"
