"""SAM 2 video predictor as a Tracker: box prompt, propagate, end the masklet on object presence.

The predictor only reads JPEG folders (or mp4 through decord), so the frames of the track interval are
written to a temporary folder, a chunk at a time: SAM 2 holds every frame of a state in memory
(~12.6 MB per frame at 1024^2 float32), so long tracks run as consecutive chunks, each seeded with the
previous chunk's last mask. Backward runs write the chunk in time order and propagate with
reverse=True, as SAM 2 does for frames before its prompt. Torch and sam2 are imported here only."""

from __future__ import annotations

import importlib.util
import math
import os
import tempfile
from collections.abc import Iterable, Iterator
from itertools import islice
from pathlib import Path

import cv2
import numpy as np

from app.engines.tracker.common import Box, StreamingTracker, mask_box
from app.values import MaskletFrame

DEFAULT_CONFIG = "configs/sam2.1/sam2.1_hiera_t.yaml"


class SAM2Tracker(StreamingTracker):
    name = "sam2"
    version = "1.1.0"

    @classmethod
    def is_available(cls) -> tuple[bool, str]:
        for module in ("torch", "sam2", "hydra", "iopath"):
            if importlib.util.find_spec(module) is None:
                return False, (f"python package {module!r} is not installed (pip install --no-deps "
                               "--no-build-isolation sam2==1.1.0 hydra-core iopath)")
        return True, "ok"

    def __init__(self, checkpoint: Path | None = None, device: str = "auto", config: str = DEFAULT_CONFIG,
                 work_width: int = 512, chunk: int = 48, min_object_score: float = 0.0, patience: int = 1,
                 mask_threshold: float = 0.0,
                 allow_random_init: bool = False, hydra_overrides: list[str] | None = None, **_: object):
        """checkpoint: local .pt of SAM 2(.1) weights. allow_random_init builds an untrained model
        (plumbing tests only; its masks mean nothing)."""
        ok, why = self.is_available()
        if not ok:
            raise RuntimeError(f"sam2 tracker unavailable: {why}")
        if checkpoint is None and not allow_random_init:
            raise RuntimeError("sam2 tracker unavailable: no checkpoint configured (set LESIONMAP_SAM2_CHECKPOINT)")
        if checkpoint is not None and not Path(checkpoint).is_file():
            raise RuntimeError(f"sam2 tracker unavailable: checkpoint {checkpoint} is not a file")
        if chunk < 2:
            raise ValueError("chunk must hold at least 2 frames")
        import torch

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if device == "cpu":
            os.environ.setdefault("SAM2_BUILD_CUDA", "0")
        from sam2.build_sam import build_sam2_video_predictor

        self.device = device
        self.config = config
        self.checkpoint = str(checkpoint) if checkpoint is not None else None
        self.work_width = work_width
        self.chunk = chunk
        self.min_object_score = min_object_score
        self.mask_threshold = mask_threshold
        self.patience = max(1, patience)
        self._torch = torch
        # The hole-filling post-process needs the CUDA extension; plain masks are fine for boxes.
        self.predictor = build_sam2_video_predictor(
            config, ckpt_path=self.checkpoint, device=device, mode="eval",
            hydra_overrides_extra=list(hydra_overrides or []), apply_postprocessing=device == "cuda")

    def info(self) -> dict:
        return {"name": self.name, "version": self.version, "config": self.config,
                "checkpoint": Path(self.checkpoint).name if self.checkpoint else None,
                "device": self.device, "chunk": self.chunk, "min_object_score": self.min_object_score,
                "mask_threshold": self.mask_threshold}

    def propagate_iter(self, frames: Iterable[np.ndarray], prompt_box: Box,
                       direction: str) -> Iterator[MaskletFrame]:
        reverse = direction == "backward"
        it = iter(frames)
        seed_frame: np.ndarray | None = None
        seed_mask: np.ndarray | None = None
        last_box = tuple(float(v) for v in prompt_box)
        misses: list[MaskletFrame] = []
        with tempfile.TemporaryDirectory(prefix="lesionmap-sam2-") as tmp:
            while True:
                new = list(islice(it, self.chunk - (0 if seed_frame is None else 1)))
                if not new:
                    return
                chunk = new if seed_frame is None else [seed_frame, *new]
                results = self._run_chunk(Path(tmp), chunk, reverse, last_box if seed_mask is None else None,
                                          seed_mask)
                skip_seed = seed_frame is not None
                for k, (mask, score) in enumerate(results):
                    if k == 0 and skip_seed:
                        continue  # the seed frame was yielded by the previous chunk
                    box = mask_box(mask)
                    present = score > self.min_object_score and box is not None
                    if k == 0 and not skip_seed:
                        box = box or last_box
                        yield MaskletFrame(tuple(prompt_box), mask, _sigmoid(score))
                        seed_mask, last_box = mask, box
                        continue
                    if not present:
                        misses.append(MaskletFrame(last_box, None, _sigmoid(score), True, "object_absent"))
                        if len(misses) >= self.patience:
                            yield misses[0]
                            return
                        continue
                    for m in misses:  # absent for fewer than `patience` frames: keep them
                        yield MaskletFrame(m.box, None, m.score)
                    misses = []
                    yield MaskletFrame(box, mask, _sigmoid(score))
                    seed_mask, last_box = mask, box
                if seed_mask is None or not seed_mask.any():
                    return
                seed_frame = chunk[-1]

    def _run_chunk(self, folder: Path, chunk: list[np.ndarray], reverse: bool, box: Box | None,
                   mask: np.ndarray | None) -> list[tuple[np.ndarray, float]]:
        """(mask, object score logit) per frame of `chunk`, chunk[0] being the prompted frame."""
        torch = self._torch
        for old in folder.glob("*.jpg"):
            old.unlink()
        n = len(chunk)
        # SAM 2 reads frames in file-name order; backward chunks are stored in time order.
        for k, rgb in enumerate(chunk):
            pos = n - 1 - k if reverse else k
            cv2.imwrite(str(folder / f"{pos:05d}.jpg"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                        [cv2.IMWRITE_JPEG_QUALITY, 95])
        start = n - 1 if reverse else 0
        out: dict[int, tuple[np.ndarray, float]] = {}
        autocast = torch.autocast("cuda", dtype=torch.bfloat16) if self.device == "cuda" else _nullcontext()
        with torch.inference_mode(), autocast:
            state = self.predictor.init_state(str(folder), offload_video_to_cpu=True)
            if mask is not None:
                self.predictor.add_new_mask(state, frame_idx=start, obj_id=1, mask=mask)
            else:
                self.predictor.add_new_points_or_box(state, frame_idx=start, obj_id=1,
                                                     box=np.asarray(box, dtype=np.float32))
            for f, _ids, logits in self.predictor.propagate_in_video(state, start_frame_idx=start,
                                                                     reverse=reverse):
                m = (logits[0, 0] > self.mask_threshold).float().cpu().numpy() > 0.5
                out[f] = (m, self._object_score(state, f))
            self.predictor.reset_state(state)
        order = range(n - 1, -1, -1) if reverse else range(n)
        return [out[f] for f in order if f in out]

    @staticmethod
    def _object_score(state: dict, f: int) -> float:
        per_obj = state["output_dict_per_obj"][0]
        entry = per_obj["cond_frame_outputs"].get(f) or per_obj["non_cond_frame_outputs"].get(f)
        if entry is None or entry.get("object_score_logits") is None:
            return math.inf  # no presence head output: trust the mask alone
        return float(entry["object_score_logits"].float().reshape(-1)[0].cpu())


def _sigmoid(x: float) -> float:
    if x == math.inf:
        return 1.0
    return float(1.0 / (1.0 + math.exp(-max(-50.0, min(50.0, x)))))


class _nullcontext:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False
