"""NanoTrack's backbone as the sightings search's appearance model (app/pipeline/proposals): the
lesion's look (nanotrack_look's template cells) correlated with a whole frame, in one backbone pass
per box size.

The backbone is fully convolutional: a frame resized so that a lesion of a box size fills
the template's centre cells gives a feature map in which every 4 x 4 window is one box of that size,
16 resized pixels apart. Frames larger than `MAX_SIDE_PX` once resized are not scanned at that size
(the lesion would be a few pixels in the source frame, too small to be worth a proposal)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from app.engines.tracker.nanotrack_files import SHIPPED_DIR
from app.engines.tracker.nanotrack_look import CELL_PX, CENTRE, Look, _crop_scale
from app.pipeline.proposals import Hit
from app.values import Box, box_iou

MAX_SIDE_PX = 800
CELLS = CENTRE.stop - CENTRE.start
# Where a window's centre lies in the resized frame: the template's centre cells sit at the middle of
# its 127-pixel crop, 2 cells (32 px) in from the window's first cell.
ORIGIN_PX = 63.5 - CELL_PX * CENTRE.start


class LookScanner(Look):
    name = "nanotrack-backbone"
    version = "1"

    def __init__(self, model_dir: Path | None = None):
        super().__init__(Path(model_dir or SHIPPED_DIR))

    def templates(self, rgb: np.ndarray, box: Box) -> np.ndarray:
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        return self.embed(bgr, box).reshape(1, -1, CELLS, CELLS)

    def scan(self, rgb: np.ndarray, templates: np.ndarray, sizes: Sequence[tuple[float, float]], top: int = 3
             ) -> list[Hit]:
        height, width = rgb.shape[:2]
        hits: list[Hit] = []
        # Largest scale first, each smaller one resized from the one before: a full-size frame is
        # shrunk once, not once per size.
        source, source_scale = rgb, 1.0
        for bw, bh in sorted(sizes, key=lambda s: _crop_scale((0.0, 0.0, *s)), reverse=True):
            scale = _crop_scale((0.0, 0.0, bw, bh))
            w, h = int(round(width * scale)), int(round(height * scale))
            if max(w, h) > MAX_SIDE_PX or min(w, h) < CELL_PX * CELLS:
                continue
            resized = cv2.resize(source, (w, h), interpolation=cv2.INTER_AREA if scale < source_scale
                                 else cv2.INTER_LINEAR)
            if scale < 1:
                source, source_scale = resized, scale
            scale = w / width
            self._net.setInput(cv2.dnn.blobFromImage(resized, swapRB=True))  # the backbone takes BGR
            f = self._net.forward()[0]
            if f.shape[1] < CELLS or f.shape[2] < CELLS:
                continue
            # every window as one row (one matrix product, not a loop over places)
            windows = np.lib.stride_tricks.sliding_window_view(f, (CELLS, CELLS), axis=(1, 2))
            rows = np.ascontiguousarray(windows.transpose(1, 2, 0, 3, 4)).reshape(-1, templates[0].size)
            norm = np.maximum(np.linalg.norm(rows, axis=1), 1e-9)
            sim = ((rows @ templates.reshape(len(templates), -1).T).max(axis=1) / norm).reshape(windows.shape[1:3])
            for i, j in _peaks(sim, top):
                cx, cy = (CELL_PX * j + ORIGIN_PX) / scale, (CELL_PX * i + ORIGIN_PX) / scale
                box = (max(0.0, cx - bw / 2), max(0.0, cy - bh / 2), min(float(width), cx + bw / 2),
                       min(float(height), cy + bh / 2))
                hits.append(Hit(box, float(sim[i, j])))
        kept: list[Hit] = []
        for hit in sorted(hits, key=lambda x: -x.similarity):
            if all(box_iou(hit.box, k.box) < 0.3 for k in kept):
                kept.append(hit)
            if len(kept) == top:
                break
        return kept


def _peaks(sim: np.ndarray, top: int) -> list[tuple[int, int]]:
    """The `top` best cells, no two within 2 cells of each other (one lesion covers a few)."""
    order = np.argsort(sim, axis=None)[::-1]
    out: list[tuple[int, int]] = []
    for flat in order:
        i, j = divmod(int(flat), sim.shape[1])
        if all(abs(i - a) > 2 or abs(j - b) > 2 for a, b in out):
            out.append((i, j))
            if len(out) == top:
                break
    return out
