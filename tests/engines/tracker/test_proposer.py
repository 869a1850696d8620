from __future__ import annotations

import cv2
import pytest
from tracker_scene import render_blob

from app.engines.tracker import proposer
from app.engines.tracker.common import box_iou


def test_csrt_is_used_where_the_contrib_build_has_it_and_mil_stands_in_otherwise(monkeypatch):
    assert proposer.resolve("mil") == "mil"
    assert proposer.resolve("csrt") == ("csrt" if hasattr(cv2, "TrackerCSRT") else "mil")
    monkeypatch.delattr(cv2, "TrackerCSRT", raising=False)
    assert proposer.resolve("csrt") == "mil"
    with pytest.raises(ValueError, match="unknown box proposer"):
        proposer.resolve("kcf")


@pytest.mark.parametrize("kind", ["csrt", "mil"])
def test_a_stock_proposer_follows_the_blob(kind):
    frames, boxes = render_blob(n=12, speed=3.0)
    p = proposer.BoxProposer(kind, frames[0], boxes[0])
    ious = [box_iou(p.update(f) or (0, 0, 0, 0), boxes[i]) for i, f in enumerate(frames[1:], start=1)]
    assert min(ious) > 0.4
