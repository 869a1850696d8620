"""VGGT (facebookresearch/vggt) as a depth engine: loads a local checkpoint, never downloads.

Interface used (vggt repository, CVPR 2025): `from vggt.models.vggt import VGGT`; `VGGT()` +
`load_state_dict(torch.load(checkpoint))`; input images (S, 3, H, W) in [0, 1] with W = 518 and H a
multiple of 14; `model(images)` returns a dict with "pose_enc" (1, S, 9), "depth" (1, S, H, W, 1),
"depth_conf" (1, S, H, W); `vggt.utils.pose_enc.pose_encoding_to_extri_intri(pose_enc, (H, W))` gives
OpenCV camera-from-world extrinsics (1, S, 3, 4) with the first frame as world. ~1.2 B parameters,
5 GB fp32; the released weights are non-commercial (a commercial checkpoint exists).

Why the model call is not tested here: `vggt` is not on the package registry (only third-party
wrappers are) and no weights may be downloaded, so only the conversion of its outputs into the
project's DepthResult (app/engines/depth/convert.py) is tested, with synthetic arrays; the model call is
isolated in `VGGTDepth._run_model`."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.engines.base import DepthEngine
from app.engines.depth.convert import depth_pose_to_result
from app.values import DepthResult

INPUT_WIDTH = 518
PATCH = 14


def vggt_input_size(width: int, height: int) -> tuple[int, int]:
    """(w, h) VGGT expects: width 518, height scaled alike and rounded to a multiple of the patch."""
    h = max(PATCH, int(round(height * INPUT_WIDTH / width / PATCH)) * PATCH)
    return INPUT_WIDTH, h


class VGGTDepth(DepthEngine):
    name = "vggt"
    version = "1"

    def __init__(self, checkpoint: str | Path | None = None, device: str = "auto", **_: Any) -> None:
        self.checkpoint = Path(checkpoint) if checkpoint else None
        self.device = device
        self._model = None

    @classmethod
    def is_available(cls) -> tuple[bool, str]:
        if importlib.util.find_spec("torch") is None:
            return False, "torch is not installed"
        if importlib.util.find_spec("vggt") is None:
            return False, ("the vggt package is not importable: it is not on the package registry; install the "
                           "facebookresearch/vggt repository (pip install -e <checkout>) and set "
                           "LESIONMAP_VGGT_CHECKPOINT to a local model.pt")
        return True, "ok"

    def _load(self):
        if self._model is not None:
            return self._model
        if self.checkpoint is None or not self.checkpoint.is_file():
            raise FileNotFoundError(f"VGGT checkpoint not found: {self.checkpoint} (set LESIONMAP_VGGT_CHECKPOINT)")
        import torch
        from vggt.models.vggt import VGGT

        dev = ("cuda" if torch.cuda.is_available() else "cpu") if self.device == "auto" else self.device
        model = VGGT()
        model.load_state_dict(torch.load(self.checkpoint, map_location="cpu"))
        self._model = model.eval().to(dev)
        self._dev = dev
        return self._model

    def _run_model(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """images (S, h, w, 3) float [0, 1] -> (depth (S, h, w), conf (S, h, w), cam_from_world (S, 3, 4))."""
        import torch
        from vggt.utils.pose_enc import pose_encoding_to_extri_intri

        model = self._load()
        h, w = images.shape[1:3]
        x = torch.from_numpy(images).permute(0, 3, 1, 2).to(self._dev)
        with torch.no_grad():
            out = model(x)
            extr, _ = pose_encoding_to_extri_intri(out["pose_enc"], (h, w))
        return (out["depth"][0, ..., 0].float().cpu().numpy(), out["depth_conf"][0].float().cpu().numpy(),
                extr[0].float().cpu().numpy())

    def estimate(self, frames: list[np.ndarray], masks: list[np.ndarray | None] | None,
                 intrinsics: np.ndarray, ref: int = 0) -> DepthResult:
        H, W = frames[0].shape[:2]
        w, h = vggt_input_size(W, H)
        imgs = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames]).astype(np.float32)
        depth, conf, extr = self._run_model(imgs / 255.0)
        return depth_pose_to_result(depth, conf, extr, intrinsics, (W, H), ref,
                                    self.info(), {"input_size": [w, h], "checkpoint": str(self.checkpoint)})
