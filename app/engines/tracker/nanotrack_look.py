"""What a box holds, as NanoTrack's own backbone sees it: a learned appearance embedding that says
whether a box is still on the lesion the physician boxed.

NanoTrack's score is no such signal (it ranks places inside its search window, and stays high on
tissue once the lesion has left the view). The backbone's features of the box's centre, compared with
the prompt's by cosine similarity, are: on the real development sets they tell boxes on the lesion
(IoU >= 0.3) from boxes off it (IoU < 0.1) with ROC AUC 0.85 (CVC-ClinicDB 1-14) and 0.93 (KUMC clip),
where the colour histogram gets 0.78 / 0.70 and NanoTrack's score 0.83 / 0.62 (NanoTrack alone's
boxes at width 480; docs/tracks-format.md)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from app.engines.tracker.nanotrack_files import verified_files
from app.values import Box

TEMPLATE_PX = 127  # NanoTrack's template size: the backbone gives 8 x 8 cells for it
CONTEXT = 0.5  # context around the box, as NanoTrack crops its template: side = sqrt((w + p)(h + p)), p = c(w + h)
CENTRE = slice(2, 6)  # the cells the box itself covers (half the crop's side for a square box)


SEARCH_PX = 255  # NanoTrack's search size: 16 x 16 cells, 16 crop pixels apart
CELL_PX = 16


class Look:
    def __init__(self, model_dir: Path):
        self._net = cv2.dnn.readNet(verified_files(Path(model_dir))["backbone"])

    def embed(self, bgr: np.ndarray, box: Box) -> np.ndarray:
        """L2-normalised backbone features of the box's centre cells."""
        scale = _crop_scale(box)
        features = self._features(bgr, centre(box), scale, TEMPLATE_PX)[:, CENTRE, CENTRE].reshape(-1)
        return features / max(float(np.linalg.norm(features)), 1e-9)

    def search(self, bgr: np.ndarray, look: np.ndarray, box: Box,
               scales: tuple[float, ...] = (0.8, 1.0, 1.25)) -> tuple[float, Box]:
        """(the best similarity to `look`, and its box) over a box's size at `scales` and every place in
        NanoTrack's search window around it (about two box sizes each way), in one backbone pass per
        scale: the lesion found again by how it looked, not by where a tracker went."""
        size = CENTRE.stop - CENTRE.start
        template = look.reshape(-1, size, size)
        best: tuple[float, Box] = (-1.0, box)
        cx, cy = centre(box)
        for s in scales:
            hw, hh = (box[2] - box[0]) * s / 2, (box[3] - box[1]) * s / 2
            scaled = (cx - hw, cy - hh, cx + hw, cy + hh)
            scale = _crop_scale(scaled)
            f = self._features(bgr, (cx, cy), scale, SEARCH_PX)
            windows = np.lib.stride_tricks.sliding_window_view(f, (size, size), axis=(1, 2))
            dot = np.einsum("cijkl,ckl->ij", windows, template)
            norm = np.sqrt(np.einsum("cijkl,cijkl->ij", windows, windows))
            sim = dot / np.maximum(norm, 1e-9)
            i, j = np.unravel_index(int(np.argmax(sim)), sim.shape)
            if sim[i, j] > best[0]:
                middle = (sim.shape[0] - 1) / 2
                dx, dy = CELL_PX * (j - middle) / scale, CELL_PX * (i - middle) / scale
                best = (float(sim[i, j]), (scaled[0] + dx, scaled[1] + dy, scaled[2] + dx, scaled[3] + dy))
        return best

    def _features(self, bgr: np.ndarray, centre: tuple[float, float], scale: float, out: int) -> np.ndarray:
        cx, cy = centre
        warp = np.float32([[scale, 0, out / 2 - cx * scale], [0, scale, out / 2 - cy * scale]])
        # NanoTrack pads what lies beyond the frame with the frame's mean colour
        fill = tuple(float(v) for v in cv2.mean(bgr)[:3])
        crop = cv2.warpAffine(bgr, warp, (out, out), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=fill)
        self._net.setInput(cv2.dnn.blobFromImage(crop))
        return self._net.forward()[0]

    @staticmethod
    def similarity(a: np.ndarray, b: np.ndarray) -> float:
        return float(a @ b)


def _crop_scale(box: Box) -> float:
    """Crop pixels per frame pixel for a box, as NanoTrack sizes its template: side sqrt((w + p)(h + p))."""
    w, h = max(1.0, box[2] - box[0]), max(1.0, box[3] - box[1])
    pad = CONTEXT * (w + h)
    return TEMPLATE_PX / float(np.sqrt((w + pad) * (h + pad)))


def centre(box: Box) -> tuple[float, float]:
    return (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
