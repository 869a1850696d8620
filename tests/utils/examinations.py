"""Two small app.synth examinations of one colon, and boxes a physician could have drawn on them."""

from __future__ import annotations

from pathlib import Path

from app.synth import SynthConfig, Truth, generate
from app.synth.followup import generate_followup


def two_examinations(root: Path) -> tuple[Truth, Truth]:
    """A 300-frame colon (longer than the realistic speed would make it, so that Layer 1 maps several
    nodes) with one lesion, and its second examination."""
    a = generate(SynthConfig(frames=300, width=160, height=144, lesions=1, seed=7, colon_length_mm=90.0), root / "a")
    return a, generate_followup(root / "a", root / "b", seed=8)


def prompts(truth: Truth, per_lesion: int = 2) -> list[tuple[int, list[float]]]:
    """(frame, box) in the middle of each of a lesion's first observations that last 3 boxed frames or more."""
    out = []
    for les in truth.manifest["lesions"]:
        for ob in les["observations"][:per_lesion]:
            boxed = [f for f in range(ob["first"], ob["last"] + 1) if dict(truth.boxes(f)).get(les["unique_id"])]
            if len(boxed) >= 3:
                frame = boxed[len(boxed) // 2]
                out.append((frame, list(dict(truth.boxes(frame))[les["unique_id"]])))
    return out
