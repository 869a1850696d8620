"""Look families of the mucosa, its texture and the light: the same anatomy and camera path rendered
as another endoscope and another patient would show them.

Layer 1 was tuned on one look; a generator written apart from this project showed that its balance
between precision and recall belonged to that look. Families let a check be kept apart from tuning:
HELD_OUT_LOOK is never used to choose a parameter, only to report on (docs/synth-format.md)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Look:
    # mucosa: albedo per channel relative to SEGMENT_COLOUR, pale patches' share, vessels' contrast
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    pale: float = 0.45
    vessel_contrast: float = 0.7
    # texture: blotch amplitude and scale, fine grain, vessel trees per area (relative)
    blotch: float = 0.10
    blotch_mm: float = 24.0
    grain: float = 0.04
    vessel_density: float = 1.0
    # light: fall-off exponent of the distance (2: a point source), specular lobes, vignetting
    falloff: float = 2.0
    spec_sharp: float = 0.55
    spec_sharp_exp: float = 90.0
    spec_broad: float = 0.02
    vignette: float = 0.45


LOOKS: dict[str, Look] = {
    "default": Look(),
    # texture family: coarse patches, strong grain, few vessels (a plainer, grainier wall)
    "coarse": Look(blotch=0.22, blotch_mm=60.0, grain=0.10, vessel_density=0.4),
    # lighting family: light that falls off faster than a point source (a narrow beam), glossy
    # mucosa with broad and strong highlights, heavier vignetting
    "glossy": Look(falloff=2.6, spec_sharp=1.2, spec_sharp_exp=40.0, spec_broad=0.08, vignette=0.6),
    # mucosa family: pale, less red mucosa with faint vessels and more pale patches
    "pale": Look(colour=(1.02, 1.45, 1.45), pale=0.7, vessel_contrast=0.35, blotch=0.06),
}
# kept out of all tuning of Layer 1: only scored
HELD_OUT_LOOK = "pale"


def look(name: str) -> Look:
    try:
        return LOOKS[name]
    except KeyError:
        raise ValueError(f"look must be one of {', '.join(LOOKS)}, not {name!r}") from None
