"""EndoFM appearance engine (Wang et al., MICCAI 2023; med-air/Endo-FM, MIT): a TimeSformer ViT-B/16 with
divided space-time attention; its 768-d CLS embedding of an 8-frame 224x224 clip is the appearance vector.

No weights ship with lesionmap and none are downloaded: the engine loads a LOCAL checkpoint
(LESIONMAP_ENDOFM_CHECKPOINT) and is unavailable otherwise, saying why. The network is re-implemented
here (written for this project, parameter names matching the published model so its state dict loads);
the architecture is read off the checkpoint (width, depth, patch grid, frames), only the head count is
a constructor argument (12 for ViT-B). torch is imported only when the engine is built.

A single crop becomes a clip by repeating it over the model's frames (the temporal attention then sees a
static clip); the embeddings are L2-normalised, so their dot product is a cosine in [-1, 1] and the
identity stage's `hist_floor` / `hist_ceiling` ramp must be recalibrated for this engine."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

from app.engines.base import Embedder
from app.engines.load import EngineUnavailable

_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)
_PREFIXES = ("module.", "backbone.", "model.", "encoder.")


def _state_dict(obj: Any) -> dict[str, Any]:
    """The backbone tensors of a checkpoint: DINO-style files hold teacher/student dicts with prefixes."""
    for key in ("teacher", "state_dict", "model", "student"):
        if isinstance(obj, dict) and key in obj and isinstance(obj[key], dict):
            obj = obj[key]
            break
    if not isinstance(obj, dict):
        raise EngineUnavailable("the EndoFM checkpoint holds no state dict")
    out = {}
    for name, value in obj.items():
        stripped = True
        while stripped:
            stripped = False
            for p in _PREFIXES:
                if name.startswith(p):
                    name, stripped = name[len(p):], True
        out[name] = value
    return out


def build_timesformer(embed_dim: int, depth: int, num_heads: int, img_size: int, patch_size: int,
                      num_frames: int, mlp_ratio: float = 4.0) -> Any:
    """A divided space-time TimeSformer backbone returning the final-normed CLS token (B, embed_dim)."""
    import torch
    from torch import nn

    class Attention(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.qkv = nn.Linear(embed_dim, embed_dim * 3, bias=True)
            self.proj = nn.Linear(embed_dim, embed_dim)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            b, n, c = x.shape
            q, k, v = self.qkv(x).reshape(b, n, 3, num_heads, c // num_heads).permute(2, 0, 3, 1, 4)
            y = torch.nn.functional.scaled_dot_product_attention(q, k, v)
            return self.proj(y.transpose(1, 2).reshape(b, n, c))

    class Mlp(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.fc1 = nn.Linear(embed_dim, int(embed_dim * mlp_ratio))
            self.act = nn.GELU()
            self.fc2 = nn.Linear(int(embed_dim * mlp_ratio), embed_dim)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.fc2(self.act(self.fc1(x)))

    class Block(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.norm1 = nn.LayerNorm(embed_dim, eps=1e-6)
            self.attn = Attention()
            self.temporal_norm1 = nn.LayerNorm(embed_dim, eps=1e-6)
            self.temporal_attn = Attention()
            self.temporal_fc = nn.Linear(embed_dim, embed_dim)
            self.norm2 = nn.LayerNorm(embed_dim, eps=1e-6)
            self.mlp = Mlp()

        def forward(self, x: torch.Tensor, t: int) -> torch.Tensor:
            # x: (B, 1 + N*T, D), patch tokens ordered patch-major, frame-minor.
            b, _, d = x.shape
            cls, patches = x[:, :1], x[:, 1:]
            n = patches.shape[1] // t
            xt = patches.reshape(b * n, t, d)  # attend across frames per patch
            patches = patches + self.temporal_fc(self.temporal_attn(self.temporal_norm1(xt)).reshape(b, n * t, d))
            xs = patches.reshape(b, n, t, d).permute(0, 2, 1, 3).reshape(b * t, n, d)  # per frame
            xs = torch.cat([cls.repeat_interleave(t, dim=0), xs], dim=1)
            res = self.attn(self.norm1(xs))
            res_cls = res[:, :1].reshape(b, t, d).mean(dim=1, keepdim=True)
            res_patch = res[:, 1:].reshape(b, t, n, d).permute(0, 2, 1, 3).reshape(b, n * t, d)
            x = torch.cat([cls + res_cls, patches + res_patch], dim=1)
            return x + self.mlp(self.norm2(x))

    class PatchEmbed(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.proj = nn.Conv2d(3, embed_dim, kernel_size=patch_size, stride=patch_size)

    class TimeSformer(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            grid = img_size // patch_size
            self.patch_embed = PatchEmbed()
            self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
            self.pos_embed = nn.Parameter(torch.zeros(1, grid * grid + 1, embed_dim))
            self.time_embed = nn.Parameter(torch.zeros(1, num_frames, embed_dim))
            self.blocks = nn.ModuleList([Block() for _ in range(depth)])
            self.norm = nn.LayerNorm(embed_dim, eps=1e-6)

        def forward(self, clip: torch.Tensor) -> torch.Tensor:
            b, _, t, h, w = clip.shape  # (B, 3, T, H, W)
            frames = clip.permute(0, 2, 1, 3, 4).reshape(b * t, 3, h, w)
            x = self.patch_embed.proj(frames).flatten(2).transpose(1, 2)  # (B*T, N, D)
            n = x.shape[1]
            x = x + self.pos_embed[:, 1:]
            x = x.reshape(b, t, n, -1).permute(0, 2, 1, 3)  # (B, N, T, D)
            x = x + self.time_embed[:, None, :t]
            x = x.reshape(b, n * t, -1)
            cls = (self.cls_token + self.pos_embed[:, :1]).expand(b, -1, -1)
            x = torch.cat([cls, x], dim=1)
            for blk in self.blocks:
                x = blk(x, t)
            return self.norm(x)[:, 0]

    return TimeSformer()


class EndoFMEmbedder(Embedder):
    name = "endofm"
    version = "1"

    @classmethod
    def is_available(cls) -> tuple[bool, str]:
        if importlib.util.find_spec("torch") is None:
            return False, "PyTorch is not installed"
        return True, "ok (needs a local checkpoint: LESIONMAP_ENDOFM_CHECKPOINT)"

    def __init__(self, checkpoint: str | Path | None = None, device: str = "auto", num_heads: int = 12,
                 batch_size: int = 8, **_: Any) -> None:
        if checkpoint is None:
            raise EngineUnavailable("EndoFM needs a local checkpoint: set LESIONMAP_ENDOFM_CHECKPOINT "
                                    "(weights are never downloaded), or use the classical embedder")
        path = Path(checkpoint)
        if not path.is_file():
            raise EngineUnavailable(f"EndoFM checkpoint {path} is not a file")
        import torch

        try:
            raw = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # a corrupt or foreign file: say what it was, not a stack trace
            raise EngineUnavailable(f"cannot read EndoFM checkpoint {path}: {exc}") from exc
        state = {k: v for k, v in _state_dict(raw).items() if not k.startswith("head.")}
        try:
            dim = int(state["cls_token"].shape[-1])
            patch = int(state["patch_embed.proj.weight"].shape[-1])
            grid = int(round((state["pos_embed"].shape[1] - 1) ** 0.5))
            frames = int(state["time_embed"].shape[1])
            depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("blocks."))
        except (KeyError, ValueError) as exc:
            raise EngineUnavailable(f"{path} is not a TimeSformer/EndoFM checkpoint (missing {exc})") from exc
        if dim % num_heads:
            raise EngineUnavailable(f"embedding width {dim} is not divisible by num_heads={num_heads}")
        self.model = build_timesformer(dim, depth, num_heads, grid * patch, patch, frames)
        missing, unexpected = self.model.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise EngineUnavailable(f"{path} does not fit the EndoFM backbone: missing {sorted(missing)[:5]}, "
                                    f"unexpected {sorted(unexpected)[:5]}")
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.model.eval().to(self.device)
        self.img_size, self.num_frames, self.dim = grid * patch, frames, dim
        self.batch_size = batch_size
        self.checkpoint = str(path)

    def info(self) -> dict[str, Any]:
        return {"name": self.name, "version": self.version, "checkpoint": self.checkpoint,
                "dim": self.dim, "frames": self.num_frames, "img_size": self.img_size}

    def embed(self, crops: list[np.ndarray], masks: list[np.ndarray | None] | None = None) -> np.ndarray:
        import cv2
        import torch

        if not crops:
            return np.zeros((0, self.dim), np.float32)
        mean = np.asarray(_MEAN, np.float32)
        std = np.asarray(_STD, np.float32)
        out = []
        for start in range(0, len(crops), self.batch_size):
            batch = []
            for crop in crops[start:start + self.batch_size]:
                img = cv2.resize(crop, (self.img_size, self.img_size), interpolation=cv2.INTER_AREA)
                img = (img.astype(np.float32) / 255.0 - mean) / std
                batch.append(np.repeat(img.transpose(2, 0, 1)[:, None], self.num_frames, axis=1))
            clip = torch.from_numpy(np.stack(batch)).to(self.device)
            with torch.inference_mode():
                feats = self.model(clip)
                feats = torch.nn.functional.normalize(feats, dim=-1)
            out.append(feats.float().cpu().numpy())
        return np.concatenate(out).astype(np.float32)
