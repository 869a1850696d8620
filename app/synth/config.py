"""Knobs of the synthetic procedure. Every value is written into the manifest, so a run can be redone."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

# Insertion order, anus to cecum; the centreline's arc length grows in this order.
SEGMENTS = ("rectum", "sigmoid", "descending", "transverse", "ascending", "cecum")


@dataclass(frozen=True)
class SynthConfig:
    frames: int = 200
    width: int = 256
    height: int = 256
    lesions: int = 3
    seed: int = 7
    fps: float = 25.0
    video_id: str | None = None          # default "synth<seed>"; lesion ids are "<video_id>_<n>"
    # Geometry. None: scale the colon with the frame count so a short clip still goes in and out.
    colon_length_mm: float | None = None
    mm_per_frame: float = 0.6            # mean travel per frame used to size the colon when length is None
    fov_deg: float = 110.0               # horizontal field of view of the pinhole camera
    far_mm: float = 160.0                # mesh window ahead of the camera; farther wall is not drawn
    ring_spacing_mm: float = 1.0         # axial resolution of the wall mesh
    ring_sectors: int | None = None      # angular resolution of the wall mesh; None: by image width
    texel_mm: float = 0.25               # mucosa texture resolution along the wall
    # Camera path: share of frames spent inserting; the rest is withdrawal with re-passes.
    insertion_share: float = 0.4
    lateral_wander: float = 0.25         # camera offset from the centreline, share of the local radius
    view_wander_deg: float = 14.0        # how far the view direction strays from the lumen
    # Degradations: share of frames carrying each (blur goes with fast motion).
    blur_share: float = 0.06
    fluid_share: float = 0.03
    bubbles_share: float = 0.04
    # Truth.
    min_box_pixels: int = 12             # fewer visible lesion pixels than this: no box in that frame
    place_bin_mm: float = 10.0           # place = arc-length bin, for revisit counting
    observation_gap_frames: int = 3      # box gaps up to this long do not split one observation
    depth_scale: float = 100.0           # depth PNG value = round(depth_mm * depth_scale), uint16
    # Encoding.
    crf: int = 18
    workers: int = 1                     # render processes; output does not depend on it

    @property
    def name(self) -> str:
        return self.video_id or f"synth{self.seed}"

    @property
    def sectors(self) -> int:
        if self.ring_sectors is not None:
            return int(self.ring_sectors)
        return 64 if self.width <= 320 else (96 if self.width <= 720 else 128)

    @property
    def length_mm(self) -> float:
        if self.colon_length_mm is not None:
            return float(self.colon_length_mm)
        # A round trip plus re-passes is about 2.6 lengths of travel.
        return float(min(1500.0, max(160.0, self.frames * self.mm_per_frame / 2.6 * 2.0)))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["length_mm"] = self.length_mm
        d["sectors"] = self.sectors
        d["name"] = self.name
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> SynthConfig:
        keys = SynthConfig.__dataclass_fields__.keys()
        return SynthConfig(**{k: v for k, v in d.items() if k in keys})
