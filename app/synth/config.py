"""Knobs of the synthetic procedure. Every value is written into the manifest, so a run can be redone."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

# Insertion order, anus to cecum; the centreline's arc length grows in this order.
SEGMENTS = ("rectum", "sigmoid", "descending", "transverse", "ascending", "cecum")

# Camera speed presets (SynthConfig.speed).
#   "realistic": the camera withdraws at withdrawal_mm_per_frame, REALISTIC_MM_PER_FRAME by default:
#     a withdrawal of at least 6 minutes at 25-30 fps (9,000-10,800 frames) over a 1.4 m colon, with
#     its back-and-forth (about 1.4 times the length), is 0.18-0.22 mm per frame; the colon is as long
#     as the frames cover at that speed (a 1,200-frame clip: about 130 mm).
#   "fast": the original sizing, from before the realistic speed, several times the motion of real
#     video (about 1 mm per withdrawal frame; the same seed renders the same procedure as before),
#     for quick tests.
SPEEDS = ("realistic", "fast")
REALISTIC_MM_PER_FRAME = 0.2
FAST_MM_PER_FRAME = 0.6              # "fast": sizes the colon as frames * 0.6 / 2.6 * 2 mm, 160 mm to 1.5 m
MIN_REALISTIC_LENGTH_MM = 60.0       # shorter clips than about 600 frames withdraw faster than asked
MAX_LENGTH_MM = 1500.0


@dataclass(frozen=True)
class SynthConfig:
    frames: int = 200
    width: int = 256
    height: int = 256
    lesions: int = 3
    seed: int = 7
    fps: float = 25.0
    video_id: str | None = None          # default "synth<seed>"; lesion ids are "<video_id>_<n>"
    # Camera speed: the preset ("realistic" or "fast", see SPEEDS above) and, with "realistic", the
    # mean camera travel along the colon per withdrawal frame, mm (|arc length change| from each frame
    # to the next after the deepest point, re-passes and pauses included). None: REALISTIC_MM_PER_FRAME;
    # with "fast" it is always None (the old sizing has no speed of its own).
    speed: str = "realistic"
    withdrawal_mm_per_frame: float | None = None
    # Geometry. None: the colon is as long as the camera covers at its speed in the frames given, so a
    # short clip still goes in and out; a length given here wins over the speed.
    colon_length_mm: float | None = None
    fov_deg: float = 110.0               # horizontal field of view of the pinhole camera
    far_mm: float = 160.0                # mesh window ahead of the camera; farther wall is not drawn
    ring_spacing_mm: float = 1.0         # axial resolution of the wall mesh
    ring_sectors: int | None = None      # angular resolution of the wall mesh; None: by image width
    texel_mm: float = 0.25               # mucosa texture resolution along the wall
    # Camera path: share of frames spent inserting; the rest is withdrawal with re-passes.
    insertion_share: float = 0.4
    lateral_wander: float = 0.25         # camera offset from the centreline, share of the local radius
    view_wander_deg: float = 14.0        # how far the view direction strays from the lumen
    # Look family of mucosa, texture and light (app/synth/looks.py); "default" is the original look.
    look: str = "default"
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

    def __post_init__(self) -> None:
        from .looks import look

        look(self.look)      # an unknown family fails here, with the names that exist
        if self.speed not in SPEEDS:
            raise ValueError(f"speed must be one of {', '.join(SPEEDS)}, not {self.speed!r}")
        if self.speed == "fast":
            # replace(cfg, speed="fast") carries the realistic value along: it has no meaning here.
            object.__setattr__(self, "withdrawal_mm_per_frame", None)
        elif self.withdrawal_mm_per_frame is None:
            object.__setattr__(self, "withdrawal_mm_per_frame", REALISTIC_MM_PER_FRAME)
        elif not float(self.withdrawal_mm_per_frame) > 0:
            raise ValueError(f"withdrawal_mm_per_frame must be positive, not {self.withdrawal_mm_per_frame}")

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
        if self.speed == "fast":
            # A round trip plus re-passes is about 2.6 lengths of travel.
            return float(min(MAX_LENGTH_MM, max(160.0, self.frames * FAST_MM_PER_FRAME / 2.6 * 2.0)))
        from .path import realistic_length_mm  # path builds on this module

        return realistic_length_mm(self.seed, self.frames, float(self.insertion_share), float(self.ring_spacing_mm),
                                   float(self.withdrawal_mm_per_frame), MIN_REALISTIC_LENGTH_MM, MAX_LENGTH_MM)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["length_mm"] = self.length_mm
        d["sectors"] = self.sectors
        d["name"] = self.name
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> SynthConfig:
        """A config from to_dict's output, a manifest's "config", or a subset of fields. A dict with
        the old colon sizing in it (mm_per_frame) and no speed: a manifest written before app.synth had
        a speed setting, which rendered at what is now speed="fast"."""
        keys = SynthConfig.__dataclass_fields__.keys()
        values = {k: v for k, v in d.items() if k in keys}
        if "speed" not in d and "mm_per_frame" in d:
            values["speed"] = "fast"
            if float(d["mm_per_frame"]) != FAST_MM_PER_FRAME and d.get("colon_length_mm") is None \
                    and d.get("length_mm") is not None:
                values["colon_length_mm"] = float(d["length_mm"])   # the length it was rendered at
        return SynthConfig(**values)
