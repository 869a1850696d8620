"""C3VD-style depth folders: `N_color.png` frames (N = 0, 1, ...), `NNNN_depth.tiff` uint16 depth
where 0..65535 maps linearly to 0..100 mm, and an optional `intrinsics.json` {fx, fy, cx, cy}.

A saturated value (65535, i.e. >= 100 mm) or 0 is not a valid depth. The same layout is written by
`write_c3vd_folder` so that synthetic ground truth goes through the identical evaluation path."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

DEPTH_MAX_MM = 100.0
DEPTH_CODE_MAX = 65535
_COLOR = re.compile(r"^(\d+)_color\.png$")
_DEPTH = re.compile(r"^(\d+)_depth\.tiff?$")


@dataclass
class C3VDFolder:
    path: Path
    name: str
    ids: list[int]  # frame numbers that have both a colour frame and a depth map, ascending
    color: dict[int, Path]
    depth: dict[int, Path]
    intrinsics: np.ndarray | None

    @property
    def n_frames(self) -> int:
        return len(self.ids)

    def frame(self, pos: int) -> np.ndarray:
        """RGB uint8 of the pos-th frame."""
        bgr = cv2.imread(str(self.color[self.ids[pos]]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read {self.color[self.ids[pos]]}")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def depth_mm(self, pos: int) -> tuple[np.ndarray, np.ndarray]:
        """(depth in mm float32, valid bool) of the pos-th frame."""
        raw = cv2.imread(str(self.depth[self.ids[pos]]), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise ValueError(f"cannot read {self.depth[self.ids[pos]]}")
        if raw.ndim == 3:
            raw = raw[..., 0]
        if raw.dtype != np.uint16:
            raise ValueError(f"{self.depth[self.ids[pos]]}: expected uint16 depth, got {raw.dtype}")
        mm = raw.astype(np.float32) * (DEPTH_MAX_MM / DEPTH_CODE_MAX)
        return mm, (raw > 0) & (raw < DEPTH_CODE_MAX)


def read_c3vd_folder(path: str | Path) -> C3VDFolder:
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"{path} is not a folder")
    color, depth = {}, {}
    for f in path.iterdir():
        if m := _COLOR.match(f.name):
            color[int(m.group(1))] = f
        elif m := _DEPTH.match(f.name):
            depth[int(m.group(1))] = f
    ids = sorted(set(color) & set(depth))
    if not ids:
        raise ValueError(f"{path} holds no N_color.png frame with a matching NNNN_depth.tiff")
    K = None
    ij = path / "intrinsics.json"
    if ij.is_file():
        d = json.loads(ij.read_text())
        try:
            K = np.array([[d["fx"], 0, d["cx"]], [0, d["fy"], d["cy"]], [0, 0, 1]], dtype=np.float64)
        except KeyError as exc:
            raise ValueError(f"{ij} lacks {exc}; it needs fx, fy, cx, cy") from exc
    return C3VDFolder(path=path, name=path.name, ids=ids, color=color, depth=depth, intrinsics=K)


def encode_depth(depth_mm: np.ndarray) -> np.ndarray:
    """mm -> C3VD uint16 code; beyond 100 mm saturates (and reads back as invalid)."""
    code = np.round(np.clip(depth_mm, 0, DEPTH_MAX_MM) * (DEPTH_CODE_MAX / DEPTH_MAX_MM))
    return code.astype(np.uint16)


def write_c3vd_folder(out: str | Path, frames: list[np.ndarray], depths_mm: list[np.ndarray],
                      intrinsics: np.ndarray | None = None, ids: list[int] | None = None) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ids = list(range(len(frames))) if ids is None else ids
    for n, rgb, d in zip(ids, frames, depths_mm, strict=True):
        cv2.imwrite(str(out / f"{n}_color.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(out / f"{n:04d}_depth.tiff"), encode_depth(d))
    if intrinsics is not None:
        K = np.asarray(intrinsics, float)
        (out / "intrinsics.json").write_text(json.dumps(
            {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}, indent=1))
    return out


def is_synth_dir(path: str | Path) -> bool:
    m = Path(path) / "manifest.json"
    if not m.is_file():
        return False
    try:
        return json.loads(m.read_text()).get("format") == "lesionmap-synth"
    except (OSError, json.JSONDecodeError):
        return False


def export_synth(synth_dir: str | Path, out: str | Path, frames: int = 32,
                 first: int = 0, last: int | None = None) -> Path:
    """A C3VD-style folder of `frames` linearly spaced frames (video frame index = N) of a synthetic
    procedure, so synthetic ground truth is scored by exactly the C3VD path (including its 0-100 mm
    range: farther truth reads back as invalid)."""
    from app.evaluation.depth import eval_indices
    from app.pipeline.video import read_frames
    from app.synth import load_truth

    truth = load_truth(synth_dir)
    last = truth.frame_count - 1 if last is None else min(last, truth.frame_count - 1)
    picks = [first + i for i in eval_indices(last - first + 1, frames)]
    got = read_frames(truth.video_path, picks)
    rgbs = [got[i] for i in picks]
    depths = [truth.depth(i) for i in picks]
    return write_c3vd_folder(out, rgbs, depths, truth.intrinsics, ids=picks)
