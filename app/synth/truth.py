"""Reading a generated procedure back: the Truth object every layer's tests and evaluations use."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .config import SEGMENTS

FORMAT = "lesionmap-synth"
FORMAT_VERSION = 1


@dataclass
class Truth:
    root: Path
    manifest: dict
    intrinsics: np.ndarray
    poses: np.ndarray
    arc_length: np.ndarray
    segment: list[str]
    phase: np.ndarray
    fov_mask: np.ndarray
    lesion_ids: list[str]
    degradations: dict[str, np.ndarray]
    _boxes: list[list] = field(repr=False, default_factory=list)

    @property
    def video_path(self) -> Path:
        return self.root / self.manifest["video"]["file"]

    @property
    def voc_dir(self) -> Path:
        return self.root / self.manifest["truth"]["voc_dir"]

    @property
    def fps(self) -> float:
        return float(self.manifest["video"]["fps"])

    @property
    def frame_count(self) -> int:
        return int(self.manifest["video"]["frame_count"])

    @property
    def size(self) -> tuple[int, int]:
        return int(self.manifest["video"]["width"]), int(self.manifest["video"]["height"])

    @property
    def insertion_end(self) -> int:
        return int(self.manifest["path"]["insertion_end_frame"])

    def withdrawal_steps(self) -> np.ndarray:
        """Camera travel along the colon from each frame to the next after insertion_end, mm (|arc
        length change|; re-passes and pauses included): the camera's withdrawal speed per frame."""
        return np.abs(np.diff(self.arc_length))[self.insertion_end:]

    def depth(self, i: int) -> np.ndarray:
        """(H, W) float32 depth in mm along the optical axis; 0 where there is no surface or outside the mask."""
        d = self.manifest["truth"]["depth"]
        img = cv2.imread(str(self.root / d["dir"] / d["pattern"].format(i)), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise FileNotFoundError(f"no depth stored for frame {i}")
        return (img.astype(np.float32) / np.float32(d["scale"])).astype(np.float32)

    def boxes(self, i: int) -> list[tuple[str, tuple[float, float, float, float]]]:
        return [(u, tuple(float(v) for v in b)) for u, b in self._boxes[i]]


def load_truth(out_dir: str | Path) -> Truth:
    root = Path(out_dir)
    manifest = json.loads((root / "manifest.json").read_text())
    if manifest.get("format") != FORMAT:
        raise ValueError(f"{root} is not a {FORMAT} directory")
    if int(manifest.get("version", 0)) > FORMAT_VERSION:
        raise ValueError(f"{root}: format version {manifest['version']} is newer than this reader")
    arr = np.load(root / manifest["truth"]["arrays"])
    boxes = json.loads((root / manifest["truth"]["boxes"]).read_text())["frames"]
    mask = cv2.imread(str(root / manifest["truth"]["fov_mask"]), cv2.IMREAD_GRAYSCALE) > 0
    seg_names = manifest["segments"]["names"]
    return Truth(
        root=root, manifest=manifest,
        intrinsics=np.asarray(manifest["camera"]["intrinsics"], np.float64),
        poses=arr["poses"].astype(np.float64),
        arc_length=arr["arc_length"].astype(np.float64),
        segment=[seg_names[k] for k in arr["segment_index"]],
        phase=arr["phase"].astype(str),
        fov_mask=mask,
        lesion_ids=[les["unique_id"] for les in manifest["lesions"]],
        degradations={k: arr[f"degraded_{k}"].astype(bool) for k in ("blur", "fluid", "bubbles")},
        _boxes=[[(b[0], b[1:5]) for b in fr] for fr in boxes],
    )


__all__ = ["Truth", "load_truth", "SEGMENTS", "FORMAT_VERSION"]
