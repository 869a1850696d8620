import sys
from pathlib import Path

import cv2
import numpy as np

from app.engines.embedder.classical import ClassicalEmbedder
from app.pipeline.identity import IdentityParams

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline" / "identity"))
from identity_helpers import render_lesion  # noqa: E402


def test_embeddings_are_unit_rows_whose_dot_is_a_similarity_in_0_1():
    emb = ClassicalEmbedder()
    crops, masks = zip(*[render_lesion(lesion, view) for lesion in range(4) for view in range(2)], strict=True)
    e = emb.embed(list(crops), list(masks))
    assert e.shape == (8, emb.dim) and e.dtype == np.float32
    assert np.allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    s = e @ e.T
    assert s.min() >= 0.0 and s.max() <= 1.0 + 1e-5
    for lesion in range(4):
        same = s[2 * lesion, 2 * lesion + 1]
        others = [s[2 * lesion, 2 * o] for o in range(4) if o != lesion]
        assert same > max(others)


def test_colour_comes_from_inside_the_mask_and_highlights_are_ignored():
    emb = ClassicalEmbedder()
    crop, mask = render_lesion(0, 0)
    altered = crop.copy()
    altered[~mask] = (20, 200, 20)  # repaint the surroundings only
    e0, e1 = emb.embed([crop, altered], [mask, mask])
    colour_dims = emb.params.hs_bins[0] * emb.params.hs_bins[1] + emb.params.ab_bins[0] * emb.params.ab_bins[1]
    assert np.allclose(e0[:colour_dims], e1[:colour_dims])
    spec = crop.copy()
    ys, xs = np.nonzero(mask)
    spec[ys[::7], xs[::7]] = 255  # white specular dots on the lesion
    e2 = emb.embed([spec], [mask])[0]
    colour_share = sum(emb.params.block_weights[:2]) / sum(emb.params.block_weights)
    assert float(e0[:colour_dims] @ e2[:colour_dims]) / colour_share > 0.98  # the colour blocks barely move


def textured(lesion, size=160):
    """A lesion crop with fine surface detail (pits, vessels), which is what SIFT keys on."""
    crop, mask = render_lesion(lesion, 0, size=size)
    rng = np.random.default_rng(lesion)
    detail = cv2.GaussianBlur(rng.normal(0, 1, (size, size)).astype(np.float32), (0, 0), 1.2)
    out = crop.astype(np.float32)
    out[mask] += 60 * detail[mask, None]
    return np.clip(out, 0, 255).astype(np.uint8), mask


def test_feature_matching_verifies_a_warped_view_and_not_another_lesion():
    emb = ClassicalEmbedder()
    crop, mask = textured(1)
    rot = cv2.getRotationMatrix2D((80, 80), 25, 1.1)
    warped = cv2.warpAffine(crop, rot, (160, 160), borderMode=cv2.BORDER_REFLECT)
    wmask = cv2.warpAffine(mask.astype(np.uint8), rot, (160, 160)).astype(bool)
    other, omask = textured(3)
    f0, f1, f2 = emb.features(crop, mask), emb.features(warped, wmask), emb.features(other, omask)
    assert emb.inliers(f0, f1) >= 15
    assert emb.inliers(f0, f2) < 8


def test_many_keypoints_on_a_few_of_the_other_view_are_not_verification():
    """One-way ratio matches let clusters of one view's keypoints land on a few of the other's,
    and RANSAC fits a homography to the pile (different synthetic polyps scored up to 43 inliers with 33
    keypoints on one side). Only one-to-one matches count."""
    emb = ClassicalEmbedder()
    rng = np.random.default_rng(5)
    desc_b = rng.uniform(0, 100, (6, 128)).astype(np.float32)
    xy_b = np.array([[10, 10], [60, 12], [30, 50], [70, 70], [12, 80], [50, 90]], np.float32)
    # eight keypoints of a within a pixel of each of b's six, their descriptors a little off b's
    xy_a = np.repeat(xy_b, 8, axis=0) + rng.uniform(-0.5, 0.5, (48, 2)).astype(np.float32)
    desc_a = np.repeat(desc_b, 8, axis=0) + rng.normal(0, 1.0, (48, 128)).astype(np.float32)
    assert emb.inliers((xy_a, desc_a), (xy_b, desc_b)) < IdentityParams().match_min_inliers
    # the same keypoints, one each, are a correspondence
    assert emb.inliers((xy_b + 0.3, desc_b + 0.5), (xy_b, desc_b)) == 6
