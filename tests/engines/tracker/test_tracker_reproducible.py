"""A track depends on the frames and the prompt alone, not on what used OpenCV's global RNG before."""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
from tracker_scene import render_blob

from app.engines.tracker.classical import ClassicalTracker
from app.engines.tracker.proposer import BoxProposer


def _track(frames, box, tracker: ClassicalTracker | None = None):
    out = (tracker or ClassicalTracker()).propagate(frames, box, "forward")
    return [(o.box, o.score, o.lost, o.reason, None if o.mask is None else hashlib.sha1(o.mask.tobytes()).hexdigest())
            for o in out]


def _move_global_rng(seed: int) -> None:
    cv2.setRNGSeed(seed)
    cv2.randu(np.empty((128, 128), np.float32), 0, 1)
    cv2.kmeans(np.random.default_rng(seed).random((200, 3), np.float32), 4, None,
               (cv2.TERM_CRITERIA_MAX_ITER, 5, 0), 1, cv2.KMEANS_PP_CENTERS)


def test_same_track_after_the_global_rng_moved():
    # a large blob on this seed: GrabCut's k-means start decides some outline pixels, and unseeded the
    # masks differed between runs (3 distinct tracks in 3 runs with the seeding taken out)
    frames, boxes = render_blob(n=30, seed=3, radius=30)
    runs = []
    for seed in (1, 777, 4242):
        _move_global_rng(seed)
        runs.append(_track(frames, boxes[0]))
    assert len(runs[0]) == 30 and not runs[0][-1][2]
    assert runs[1] == runs[0] and runs[2] == runs[0]


def test_one_tracker_for_many_prompts_tracks_each_as_a_fresh_one_would():
    # the worker and analyze build one tracker and hand it every prompt in turn; a track that ended
    # on an occlusion (its proposer running) comes first
    first_frames, first_boxes = render_blob(n=30, occlude_from=15)
    frames, boxes = render_blob(n=30, seed=3, radius=30)
    shared = ClassicalTracker()
    _track(first_frames, first_boxes[0], shared)
    assert _track(frames, boxes[0], shared) == _track(frames, boxes[0])


def _proposals(kind: str, frames, box, seed: int) -> list:
    _move_global_rng(seed)
    p = BoxProposer(kind, frames[0], box)
    return [p.update(f) for f in frames[1:]]


def test_csrt_proposer_ignores_the_global_rng():
    # MIL, the stand-in where CSRT is missing, fails this: its random features come from a generator
    # cv2.setRNGSeed does not reach, and two runs with the same seed differ (see proposer.py)
    frames, boxes = render_blob(n=12, seed=1)
    a, b = (_proposals("csrt", frames, boxes[0], seed) for seed in (0, 99))
    assert a == b and all(box is not None for box in a)
