"""Adapter for a learned place descriptor (NetVLAD / GeM style) from a LOCAL checkpoint.

The checkpoint is a TorchScript module (torch.jit.save of the model) mapping a float batch
(B, 3, H, W), ImageNet-normalised RGB, to (B, D) descriptors. ColonMapper's NetVLAD takes 480x640
input; that size is the default. Nothing is downloaded: without a checkpoint file, or without torch,
the engine reports itself unavailable and the classical descriptor stays the default."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

from app.engines.base import Descriptor

_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
_STD = np.array([0.229, 0.224, 0.225], np.float32)


class NetVLADDescriptor(Descriptor):
    name = "netvlad"
    version = "torchscript/1"

    @classmethod
    def is_available(cls) -> tuple[bool, str]:
        if importlib.util.find_spec("torch") is None:
            return False, "torch is not installed"
        return True, "ok (needs a local TorchScript checkpoint: LESIONMAP_NETVLAD_CHECKPOINT)"

    def __init__(self, checkpoint: Path | str | None = None, device: str = "auto",
                 input_size: tuple[int, int] = (640, 480), batch: int = 16, **_: Any):
        if checkpoint is None or not Path(checkpoint).is_file():
            raise FileNotFoundError(
                f"NetVLAD checkpoint {checkpoint!r} is not a file: set LESIONMAP_NETVLAD_CHECKPOINT to a "
                "local TorchScript export, or use the classical descriptor")
        import torch  # lazily: the pipeline never imports torch at module level

        self._torch = torch
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = device
        self.model = torch.jit.load(str(checkpoint), map_location=device).eval()
        self.input_size, self.batch = input_size, batch
        self.checkpoint = str(checkpoint)

    def _tensor(self, frames: list[np.ndarray], mask: np.ndarray | None) -> Any:
        import cv2

        w, h = self.input_size
        out = []
        for f in frames:
            x = f if mask is None else np.where(mask[..., None], f, 0).astype(np.uint8)
            x = cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
            out.append(((x - _MEAN) / _STD).transpose(2, 0, 1))
        return self._torch.from_numpy(np.stack(out)).to(self.device)

    def describe(self, frames: list[np.ndarray], mask: np.ndarray | None = None) -> np.ndarray:
        torch = self._torch
        chunks = []
        with torch.inference_mode():
            for s in range(0, len(frames), self.batch):
                d = self.model(self._tensor(frames[s:s + self.batch], mask)).float()
                chunks.append(torch.nn.functional.normalize(d.flatten(1), dim=1).cpu().numpy())
        return np.vstack(chunks).astype(np.float32) if chunks else np.zeros((0, 1), np.float32)

    def info(self) -> dict[str, Any]:
        return {**super().info(), "checkpoint": self.checkpoint, "input_size": list(self.input_size)}
