"""A contact sheet of frames over depth maps, for a person to check that it looks like colonoscopy."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .config import SynthConfig
from .renderer import build_world, render_frame


def _depth_colour(depth: np.ndarray, far: float) -> np.ndarray:
    d = np.clip(depth / far, 0, 1)
    img = cv2.applyColorMap((255 * (1 - d)).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    img[depth <= 0] = 0
    return img


def contact_sheet(cfg: SynthConfig, out_png: str | Path, columns: int = 6, rows: int = 2,
                  tile_width: int = 256) -> Path:
    """rows x columns frames spread over the procedure; each tile is the frame with its depth below,
    lesion boxes drawn in green and a caption (frame, phase, segment, arc length)."""
    world = build_world(cfg)
    n = columns * rows
    idx = np.linspace(0, cfg.frames - 1, n).round().astype(int)
    tiles = []
    scale = tile_width / cfg.width
    th = int(round(cfg.height * scale))
    for i in idx:
        fr = render_frame(world, int(i))
        rgb = fr.rgb.copy()
        for _uid, (x0, y0, x1, y1) in fr.boxes:
            cv2.rectangle(rgb, (int(x0), int(y0)), (int(x1) - 1, int(y1) - 1), (60, 255, 60), max(1, cfg.width // 256))
        a = cv2.resize(rgb, (tile_width, th), interpolation=cv2.INTER_AREA)
        b = cv2.resize(_depth_colour(fr.depth, cfg.far_mm * 0.6), (tile_width, th), interpolation=cv2.INTER_NEAREST)
        cap = f"{i} {fr.phase[:4]} {fr.segment[:5]} {fr.arc_length:.0f}mm"
        if fr.degradations:
            cap += " " + ",".join(d[:4] for d in fr.degradations)
        cv2.putText(a, cap, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([a, b], axis=0))
    grid = [np.concatenate(tiles[r * columns:(r + 1) * columns], axis=1) for r in range(rows)]
    sheet = np.concatenate(grid, axis=0)
    out = Path(out_png)
    cv2.imwrite(str(out), sheet[..., ::-1])
    return out
