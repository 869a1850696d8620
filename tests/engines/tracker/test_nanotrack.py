"""The default Layer 2 engine: NanoTrack v2 (shipped, checksummed) held to account by optical flow.

The scenes are made here: no real development set enters a test."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
from tracker_scene import render_blob

from app.core.config import Settings
from app.engines.load import load_engine
from app.engines.tracker.common import box_iou
from app.engines.tracker.nanotrack import NanoTracker
from app.engines.tracker.nanotrack_files import FILES, SHIPPED_DIR, ModelFileError, verified_files


def test_the_shipped_model_is_the_default_and_its_checksums_hold():
    files = verified_files(SHIPPED_DIR)
    assert set(files) == {"backbone", "neckhead"}
    assert (SHIPPED_DIR / "LICENSE").is_file() and (SHIPPED_DIR / "NOTICE").is_file()
    engine = load_engine("tracker", Settings())
    assert isinstance(engine, NanoTracker) and engine.info()["name"] == "nanotrack"


def _copy(tmp_path):
    for name, _ in FILES.values():
        shutil.copy(SHIPPED_DIR / name, tmp_path / name)
    return tmp_path


def test_a_missing_file_names_its_path_and_the_classical_setting(tmp_path):
    _copy(tmp_path)
    (tmp_path / FILES["neckhead"][0]).unlink()
    with pytest.raises(ModelFileError) as err:
        NanoTracker(model_dir=tmp_path)
    assert str(tmp_path / FILES["neckhead"][0]) in str(err.value)
    assert "LESIONMAP_TRACKER_ENGINE=classical" in str(err.value)


def test_a_damaged_file_is_refused_at_start(tmp_path, monkeypatch):
    _copy(tmp_path)
    path = tmp_path / FILES["backbone"][0]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="damaged"):
        NanoTracker(model_dir=tmp_path)
    monkeypatch.setenv("LESIONMAP_NANOTRACK_DIR", str(tmp_path))
    with pytest.raises(ValueError) as err:  # the settings check stops the program before any job
        Settings()
    assert str(path) in str(err.value) and "LESIONMAP_TRACKER_ENGINE=classical" in str(err.value)
    monkeypatch.setenv("LESIONMAP_TRACKER_ENGINE", "classical")
    assert Settings().tracker_engine == "classical"  # the way out the message names works


def test_follows_a_moving_textured_blob_with_a_mask():
    frames, boxes = render_blob(n=30)
    out = NanoTracker().propagate(frames, boxes[0], "forward")
    assert len(out) == 30 and not any(o.lost or o.missing for o in out)
    ious = [box_iou(o.box, boxes[i]) for i, o in enumerate(out)]
    assert np.mean(ious) > 0.7
    assert all(o.mask is not None and o.mask.shape == frames[0].shape[:2] for o in out)


def panned_scene(n: int = 40, size=(320, 240), speed: float = 9.0, seed: int = 3):
    """A camera panning over mucosa-like texture with a low-contrast raised lesion on it: the view
    moves down the wall, so the lesion slides out through the top edge and the pan goes on over tissue
    that looks like it (the failure a stock tracker makes on real footage: it settles on that tissue
    along the edge and reports it as the lesion)."""
    rng = np.random.default_rng(seed)
    w, h = size
    tall = h + int(speed * n) + 40
    base = cv2.GaussianBlur(rng.integers(0, 255, (tall, w, 3), dtype=np.uint8), (0, 0), 3)
    vessels = cv2.GaussianBlur(rng.integers(0, 255, (tall, w), dtype=np.uint8), (0, 0), 1.2)
    wall = 0.25 * base + 0.75 * np.array([200, 120, 95])
    wall[..., 1:] -= (vessels[..., None] > 150) * 25.0  # thin dark-red vessels, as on real mucosa
    r = 26
    cy0, cx0 = int(h * 0.45), int(w * 0.45)
    yy, xx = np.mgrid[:tall, :w]
    dist = np.hypot((xx - cx0) / r, (yy - cy0) / (0.8 * r))
    bump = np.clip(1.2 - dist, 0, 1)[..., None]
    wall = wall * (1 - 0.5 * bump) + 0.5 * bump * np.array([235, 170, 140])  # paler, smoother, raised
    wall = np.clip(wall, 0, 255).astype(np.uint8)
    frames, boxes = [], {}
    lesion = (cx0 - r, cy0 - int(0.8 * r), cx0 + r, cy0 + int(0.8 * r))
    for i in range(n):
        off = int(round(speed * i))
        frames.append(np.ascontiguousarray(wall[off:off + h]))
        y0, y1 = lesion[1] - off, lesion[3] - off
        if y1 > 0:
            boxes[i] = (float(lesion[0]), float(max(0, y0)), float(lesion[2]), float(y1))
    return frames, boxes


def test_a_lesion_sliding_out_of_view_ends_the_track_instead_of_a_wrong_box():
    frames, boxes = panned_scene()
    gone = min(i for i in range(len(frames)) if i not in boxes)  # the first frame without the lesion
    tracker = load_engine("tracker", Settings())  # the default engine, as a procedure runs it
    out = tracker.propagate(frames, boxes[0], "forward")
    claimed = [i for i, o in enumerate(out) if not (o.lost or getattr(o, "missing", False))]
    assert claimed, "the lesion was followed while in view"
    assert max(claimed) < gone + 3, f"boxes claimed up to frame {max(claimed)}, the lesion left at {gone}"
    wrong = [i for i in claimed if i not in boxes or box_iou(out[i].box, boxes[i]) < 0.1]
    assert not wrong, f"frames {wrong} report a box that is not the lesion"
    assert len(claimed) >= 0.6 * gone  # followed while it was there, not ended at once


def test_backward_is_reverse_order_and_a_tiny_prompt_is_not_propagated():
    frames, boxes = render_blob(n=20)
    back = NanoTracker().propagate(frames[::-1], boxes[19], "backward")
    assert len(back) == 20 and box_iou(back[-1].box, boxes[0]) > 0.5
    tiny = NanoTracker().propagate(frames, (10.0, 10.0, 14.0, 14.0), "forward")
    assert len(tiny) == 2 and tiny[-1].lost and tiny[-1].reason == "too_small"
