"""Appearance term: which view pair speaks for the two tracks."""

import numpy as np
import pytest

from app.pipeline.identity import IdentityParams, TrackInput, TrackView
from app.pipeline.identity.appearance import AppearanceIndex, appearance_terms


class FixedEmbedder:
    """Hands out the given unit rows in view order (the appearance index embeds all views at once)."""

    def __init__(self, rows):
        self.rows = np.asarray(rows, dtype=np.float32)

    def embed(self, crops, masks):
        assert len(crops) == len(self.rows)
        return self.rows


def _view(frame, pixels):
    mask = np.zeros((40, 40), bool)
    mask.flat[:pixels] = True
    return TrackView(frame, np.zeros((40, 40, 3), np.uint8), mask)


def test_the_view_pair_with_the_most_evidence_counts_not_the_most_similar_small_pair():
    """Seen on app.synth seed 11, realistic speed: the most similar view pair held a small view, and
    its reliability scaled the colour term down to 0.43 although a pair of large views was nearly as
    similar. The pair with the most evidence (ramped similarity x reliability) is the one that counts."""
    p = IdentityParams()
    small_pixels = p.reliable_view_pixels // 2 + 10  # above min_view_pixels: compared, half reliable
    a = TrackInput(1, np.arange(0, 2), np.zeros(2, bool), [_view(0, small_pixels), _view(1, 900)])
    b = TrackInput(2, np.arange(500, 502), np.zeros(2, bool), [_view(500, small_pixels), _view(501, 900)])
    # a's small view . b's small view = 0.995; a's large . b's large = 0.99; across sizes 0
    rows = [[1, 0, 0, 0], [0, 0, 1, 0], [0.995, np.sqrt(1 - 0.995 ** 2), 0, 0], [0, 0, 0.99, np.sqrt(1 - 0.99 ** 2)]]
    index = AppearanceIndex.build([a, b], FixedEmbedder(rows))
    terms = appearance_terms(index, 1, 2, p)
    assert terms["views"] == (1, 501)
    assert terms["reliability"] == 1.0
    assert terms["hist_raw"] == pytest.approx(0.99, abs=1e-6)
    assert terms["hist"] == pytest.approx((0.99 - p.hist_floor) / (p.hist_ceiling - p.hist_floor), abs=1e-5)
    # Nothing above the ramp's floor: the most similar pair, as before.
    low = [[1, 0, 0, 0], [0, 0, 1, 0], [0.9, np.sqrt(1 - 0.9 ** 2), 0, 0], [0, 0, 0.8, 0.6]]
    terms = appearance_terms(AppearanceIndex.build([a, b], FixedEmbedder(low)), 1, 2, p)
    assert terms["views"] == (0, 500) and terms["hist"] == 0.0
