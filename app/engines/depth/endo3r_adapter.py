"""Endo3R (wrld/Endo3R, MICCAI 2025) as a depth engine: loads a local checkpoint, never downloads.

Endo3R is DUSt3R/MonST3R ViT-L with a Spann3R-style spatial memory and RAFT; weights endo3r.pth plus
the DUSt3R ViT-L 512 checkpoint (~2.13 GB). Its demo (demo.py --demo_path frames --resolution
224|320|512) yields per-frame pointmaps in the first frame's coordinates with confidences (plus
c2w poses, intrinsics and depths derived from them). The adapter feeds the interval's frames at the
chosen resolution, takes the pointmaps + confidences, and converts them with
`pointmaps_to_result` (PnP per frame with the known intrinsics; tested here with synthetic
pointmaps).

Why the model call is not tested here: Endo3R is not a package on any registry (a research repository
whose dust3r parts are CC BY-NC-SA), its weights may not be downloaded, and its Python entry point is
the repository's own demo code. The adapter expects that repository on PYTHONPATH exposing
`endo3r.model.Endo3R` (construction from the two checkpoints, and a `reconstruct(images) ->
(pts3d (S, H, W, 3), conf (S, H, W))` call); if the repository's layout differs, `_run_model` is the
one place to adapt."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.engines.base import DepthEngine
from app.engines.depth.convert import pointmaps_to_result
from app.values import DepthResult


class Endo3RDepth(DepthEngine):
    name = "endo3r"
    version = "1"

    def __init__(self, checkpoint: str | Path | None = None, device: str = "auto", resolution: int = 320,
                 dust3r_checkpoint: str | Path | None = None, **_: Any) -> None:
        self.checkpoint = Path(checkpoint) if checkpoint else None
        self.dust3r_checkpoint = Path(dust3r_checkpoint) if dust3r_checkpoint else None
        self.device = device
        self.resolution = int(resolution)
        self.work_width = self.resolution
        self._model = None

    @classmethod
    def is_available(cls) -> tuple[bool, str]:
        if importlib.util.find_spec("torch") is None:
            return False, "torch is not installed"
        if importlib.util.find_spec("endo3r") is None:
            return False, ("the Endo3R code is not importable: it is not on any package registry; put the "
                           "wrld/Endo3R repository on PYTHONPATH and set LESIONMAP_ENDO3R_CHECKPOINT to a local "
                           "endo3r.pth")
        return True, "ok"

    def _run_model(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """images (S, h, w, 3) float [0, 1] -> (pts3d (S, h, w, 3), conf (S, h, w))."""
        import torch

        if self.checkpoint is None or not self.checkpoint.is_file():
            raise FileNotFoundError(f"Endo3R checkpoint not found: {self.checkpoint} "
                                    "(set LESIONMAP_ENDO3R_CHECKPOINT)")
        if self._model is None:
            from endo3r.model import Endo3R  # the repository's model class

            dev = ("cuda" if torch.cuda.is_available() else "cpu") if self.device == "auto" else self.device
            self._model = Endo3R(ckpt_path=str(self.checkpoint),
                                 dust3r_ckpt=None if self.dust3r_checkpoint is None else str(self.dust3r_checkpoint))
            self._model = self._model.eval().to(dev)
            self._dev = dev
        x = torch.from_numpy(images).permute(0, 3, 1, 2).float().to(self._dev)
        with torch.no_grad():
            pts, conf = self._model.reconstruct(x)
        return pts.float().cpu().numpy(), conf.float().cpu().numpy()

    def estimate(self, frames: list[np.ndarray], masks: list[np.ndarray | None] | None,
                 intrinsics: np.ndarray, ref: int = 0) -> DepthResult:
        H, W = frames[0].shape[:2]
        w = self.resolution
        h = max(16, int(round(H * w / W / 16)) * 16)  # ViT patch 16
        imgs = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames]).astype(np.float32)
        pts, conf = self._run_model(imgs / 255.0)
        return pointmaps_to_result(pts, conf, intrinsics, (W, H), ref, self.info(),
                                   {"resolution": [w, h], "checkpoint": str(self.checkpoint)})
