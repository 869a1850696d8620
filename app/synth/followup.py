"""A second examination of the same colon (`lesionmap synth OUT --same-colon-as DIR`).

The anatomy (centreline, folds, mucosa) and the lesions are the earlier procedure's: they are rebuilt
from its config with its colon length fixed, so arc length in both truth files is measured along one
centreline and is the place correspondence. What a second examination changes is drawn from the new
seed: the camera path and its speed (another frame count over the same colon), the light, the bowel
preparation (a tint of the mucosa and more fluid and bubbles), the scope's roll, and the lesions'
course: some grow, one may have been removed, a new one may have appeared. Lesion unique ids are
kept, so identity across the two is unique-id equality; a new lesion gets `<earlier video>_new<n>`.
Everything drawn is written to the manifest's `same_colon_as` section (docs/synth-format.md)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .anatomy import build_colon
from .config import SynthConfig
from .lesions import Lesion, build_lesion_mesh, place_lesions, wall_point
from .path import build_path
from .renderer import Shading, World, assemble_world, build_world
from .texture import build_atlas
from .truth import Truth, load_truth

SECTION = "same_colon_as"
# a new lesion keeps at least this far (mm of arc length) from every kept one, so that it is new in place
NEW_LESION_CLEARANCE_MM = 20.0


@dataclass(frozen=True)
class Followup:
    """What the second examination draws anew; `from_seed` draws it, the manifest records it."""
    seed: int
    frames: int
    insertion_share: float
    view_wander_deg: float
    lateral_wander: float
    roll_offset_rad: float
    gain: float
    gamma: float
    vignette: float
    tint: tuple[float, float, float]       # multiplies the mucosa albedo (bowel preparation)
    fluid_share: float
    bubbles_share: float
    growth: dict[str, float]               # unique id -> diameter factor (> 1)
    removed: tuple[str, ...]
    new: int                               # lesions that appeared since

    @staticmethod
    def from_seed(earlier: SynthConfig, lesion_ids: list[str], seed: int, frames: int | None = None,
                  growth_share: float = 0.5, removal_chance: float = 0.5, new_chance: float = 0.5) -> Followup:
        rng = np.random.default_rng([seed, 11])
        n = frames if frames is not None else int(round(earlier.frames * rng.uniform(0.8, 1.25)))
        growth = {uid: round(float(rng.uniform(1.15, 1.6)), 3) for uid in lesion_ids if rng.uniform() < growth_share}
        # the first lesion is never removed: a removal among the others keeps at least one pair to find
        removed = ()
        if len(lesion_ids) > 1 and rng.uniform() < removal_chance:
            removed = (lesion_ids[1 + int(rng.integers(len(lesion_ids) - 1))],)
        growth = {k: v for k, v in growth.items() if k not in removed}
        tint = tuple(round(float(v), 3) for v in (rng.uniform(0.95, 1.05), rng.uniform(0.9, 1.12),
                                                  rng.uniform(0.85, 1.1)))
        return Followup(
            seed=seed, frames=max(2, n), insertion_share=round(float(rng.uniform(0.35, 0.45)), 3),
            view_wander_deg=round(float(rng.uniform(10.0, 18.0)), 2),
            lateral_wander=round(float(rng.uniform(0.15, 0.35)), 3),
            roll_offset_rad=round(float(rng.uniform(-np.pi, np.pi)), 4),
            gain=round(float(Shading.gain * rng.uniform(0.75, 1.35)), 1),
            gamma=round(float(rng.uniform(1.45, 1.8)), 3), vignette=round(float(rng.uniform(0.35, 0.55)), 3),
            tint=tint,  # type: ignore[arg-type]
            fluid_share=round(float(earlier.fluid_share * rng.uniform(1.0, 2.5)), 4),
            bubbles_share=round(float(earlier.bubbles_share * rng.uniform(1.0, 2.5)), 4),
            growth=growth, removed=removed, new=int(rng.uniform() < new_chance))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["tint"] = list(self.tint)
        d["removed"] = list(self.removed)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Followup:
        return Followup(**{**d, "tint": tuple(d["tint"]), "removed": tuple(d["removed"]),
                           "growth": dict(d["growth"])})


def anatomy_config(earlier: SynthConfig) -> SynthConfig:
    """The earlier config with its colon length fixed: the colon no longer depends on the frame count."""
    return replace(earlier, colon_length_mm=earlier.length_mm)


def followup_config(earlier: SynthConfig, follow: Followup) -> SynthConfig:
    """The second examination's own config (its seed draws the path and the degradations)."""
    return replace(anatomy_config(earlier), seed=follow.seed, frames=follow.frames,
                   insertion_share=follow.insertion_share, view_wander_deg=follow.view_wander_deg,
                   lateral_wander=follow.lateral_wander, fluid_share=follow.fluid_share,
                   bubbles_share=follow.bubbles_share, video_id=f"{earlier.name}_b{follow.seed}")


# a grown polyp may reach further into the lumen than place_lesions' 0.45 of the wall radius
GROWN_MAX_RADIUS_SHARE = 0.55


def _grown(colon, les: Lesion, factor: float) -> Lesion:
    _, _, r_wall = wall_point(colon, les.s, les.theta)
    diam = float(max(les.diameter_mm, min(les.diameter_mm * factor, GROWN_MAX_RADIUS_SHARE * r_wall)))
    scale = diam / les.diameter_mm
    return replace(les, diameter_mm=diam, head_centre=les.base + (les.head_centre - les.base) * scale)


def followup_lesions(earlier: SynthConfig, follow: Followup, colon) -> list[Lesion]:
    """The earlier lesions, grown or removed, plus the new ones; indices renumbered (the mesh and the
    object map number lesions by position), unique ids kept."""
    base = anatomy_config(earlier)
    kept = [(_grown(colon, les, follow.growth[les.unique_id]) if les.unique_id in follow.growth else les)
            for les in place_lesions(base, colon) if les.unique_id not in follow.removed]
    fresh: list[Lesion] = []
    # candidates from another draw of the placement, the first far enough from every kept lesion
    for draw in range(50):
        if len(fresh) >= follow.new:
            break
        for cand in place_lesions(replace(base, seed=follow.seed * 1000 + draw, lesions=max(3, earlier.lesions)), colon):
            if all(abs(cand.s - other.s) >= NEW_LESION_CLEARANCE_MM for other in kept + fresh):
                fresh.append(replace(cand, unique_id=f"{earlier.name}_new{len(fresh) + 1}"))
                break
    return [replace(les, index=i + 1) for i, les in enumerate(kept + fresh)]


def _rolled(poses: np.ndarray, angle: float) -> np.ndarray:
    """The camera turned about its optical axis by `angle` (the scope held at another orientation)."""
    c, s = np.cos(angle), np.sin(angle)
    out = poses.copy()
    x, y = poses[:, :3, 0], poses[:, :3, 1]
    out[:, :3, 0] = c * x + s * y
    out[:, :3, 1] = -s * x + c * y
    return out


def build_followup_world(earlier: SynthConfig, follow: Followup) -> World:
    base = anatomy_config(earlier)
    cfg = followup_config(earlier, follow)
    colon = build_colon(base)
    atlas, tex_mm, tpr = build_atlas(base, colon)
    atlas = (atlas * np.asarray(follow.tint, np.float32)).astype(atlas.dtype)
    lesions = followup_lesions(earlier, follow, colon)
    mesh = build_lesion_mesh(base, colon, lesions)
    path = build_path(cfg, colon)
    path = replace(path, poses=_rolled(path.poses, follow.roll_offset_rad))
    shading = Shading(gain=follow.gain, gamma=follow.gamma, vignette=follow.vignette)
    return assemble_world(cfg, colon, atlas, tex_mm, tpr, lesions, mesh, path, shading)


def generate_followup(earlier_dir: str | Path, out_dir: str | Path, seed: int | None = None,
                      frames: int | None = None, workers: int = 1) -> Truth:
    """Render the second examination of `earlier_dir`'s colon into `out_dir` and return its Truth."""
    from .writer import generate

    earlier = load_truth(earlier_dir)
    if SECTION in earlier.manifest:
        raise ValueError(f"{earlier_dir} is itself a later examination: render every examination against the "
                         f"first one ({earlier.manifest[SECTION]['earlier']['dir']})")
    cfg_a = SynthConfig.from_dict(earlier.manifest["config"])
    if seed is None:
        seed = cfg_a.seed + 1
    if seed == cfg_a.seed:
        raise ValueError("the second examination needs a seed other than the earlier one's: the seed draws "
                         "its path, light and preparation")
    follow = Followup.from_seed(cfg_a, list(earlier.lesion_ids), seed, frames)
    cfg = replace(followup_config(cfg_a, follow), workers=max(1, workers))
    truth = generate(cfg, out_dir, partial(build_followup_world, cfg_a, follow))
    now = [les["unique_id"] for les in truth.manifest["lesions"]]
    before = {les["unique_id"]: les["diameter_mm"] for les in earlier.manifest["lesions"]}
    # the growth that took place: a lesion near the lumen's limit grows less than drawn
    grown = {les["unique_id"]: round(les["diameter_mm"] / before[les["unique_id"]], 3)
             for les in truth.manifest["lesions"]
             if les["unique_id"] in before and les["diameter_mm"] > before[les["unique_id"]] + 1e-9}
    truth.manifest[SECTION] = {
        "earlier": {"video_id": cfg_a.name, "dir": str(Path(earlier_dir).resolve())},
        "earlier_config": cfg_a.to_dict(),
        "followup": follow.to_dict(),
        "place": "truth.npz arc_length is measured along the earlier examination's centreline: equal arc "
                 "length is the same place",
        "lesions": {"same": [u for u in now if u in earlier.lesion_ids], "grown": grown,
                    "removed": list(follow.removed), "new": [u for u in now if u not in earlier.lesion_ids]},
    }
    (Path(out_dir) / "manifest.json").write_text(json.dumps(truth.manifest, indent=1))
    return load_truth(out_dir)


def world_of(truth: Truth) -> World:
    """The world a procedure was rendered from: a second examination's, or build_world's."""
    section = truth.manifest.get(SECTION)
    if section is None:
        return build_world(SynthConfig.from_dict(truth.manifest["config"]))
    return build_followup_world(SynthConfig.from_dict(section["earlier_config"]), Followup.from_dict(section["followup"]))
