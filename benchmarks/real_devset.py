"""Layer 2's real development set: CVC-ClinicDB sequences 1-14, rebuilt from a local git copy.

    python benchmarks/real_devset.py --git-dir DIR [--out ~/.cache/lesionmap/cvc-dev]

DIR is a bare git copy of the public repository that carries CVC-ClinicDB as PNGs
(`data/PNG/Original/N.png`, `data/PNG/Ground Truth/N.png`, N = 1..612; see
shared/reference/real-data.md). Only sequences 1-14 (frames 1-297) are read: frames 298-612 are
reserved for independent evaluation and this script never opens them.

The frames' terms (research and education only, no redistribution; Bernal et al., Comput. Med. Imaging
Graph. 43:99-111, 2015) keep them out of the git tree, so the set is written to a folder outside it:
OUT/seqNN/NNN.png (RGB) and OUT/seqNN/NNN_mask.png, plus OUT/manifest.json with the source commit,
the frame ranges and each frame's ground-truth boxes (one per connected polyp region). Running it
again over an existing folder rewrites it from the git copy.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import cv2
import numpy as np

# 1-based frame ranges of the development sequences (shared/reference/real-data.md)
SEQUENCES = [(1, 25), (26, 50), (51, 67), (68, 78), (79, 103), (104, 126), (127, 151), (152, 177),
             (178, 199), (200, 205), (206, 227), (228, 252), (253, 277), (278, 297)]
RESERVED_FROM = 298
MIN_REGION_SHARE = 0.02  # a mask component under this share of the frame's largest one is label noise
DEFAULT_OUT = Path.home() / ".cache" / "lesionmap" / "cvc-dev"


def _blob(git_dir: Path, path: str) -> bytes:
    return subprocess.run(["git", f"--git-dir={git_dir}", "show", f"HEAD:{path}"], check=True,
                          capture_output=True).stdout


def _decode(data: bytes, flags: int) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise ValueError("not an image")
    return img


def region_boxes(mask: np.ndarray) -> list[list[int]]:
    """Boxes (x0, y0, x1, y1, exclusive) of the mask's polyp regions, largest first."""
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return []
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = [i + 1 for i in np.argsort(-areas) if areas[i] >= MIN_REGION_SHARE * areas.max()]
    return [[int(stats[i, 0]), int(stats[i, 1]), int(stats[i, 0] + stats[i, 2]), int(stats[i, 1] + stats[i, 3])]
            for i in keep]


def build(git_dir: Path, out: Path) -> dict:
    commit = subprocess.run(["git", f"--git-dir={git_dir}", "rev-parse", "HEAD"], check=True,
                            capture_output=True, text=True).stdout.strip()
    out.mkdir(parents=True, exist_ok=True)
    manifest = {"source": "CVC-ClinicDB (Bernal et al. 2015), research and education use only",
                "git_commit": commit, "sequences": []}
    for k, (a, b) in enumerate(SEQUENCES, start=1):
        assert b < RESERVED_FROM
        seq_dir = out / f"seq{k:02d}"
        seq_dir.mkdir(exist_ok=True)
        frames = []
        for n in range(a, b + 1):
            rgb = _decode(_blob(git_dir, f"data/PNG/Original/{n}.png"), cv2.IMREAD_COLOR)
            gt = _decode(_blob(git_dir, f"data/PNG/Ground Truth/{n}.png"), cv2.IMREAD_GRAYSCALE) > 127
            cv2.imwrite(str(seq_dir / f"{n:03d}.png"), rgb)
            cv2.imwrite(str(seq_dir / f"{n:03d}_mask.png"), gt.astype(np.uint8) * 255)
            frames.append({"n": n, "image": f"{seq_dir.name}/{n:03d}.png",
                           "mask": f"{seq_dir.name}/{n:03d}_mask.png", "boxes": region_boxes(gt)})
        manifest["sequences"].append({"name": seq_dir.name, "first": a, "last": b, "frames": frames})
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--git-dir", type=Path, required=True, help="bare git copy of the source repository")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    args = ap.parse_args()
    m = build(args.git_dir, args.out)
    n = sum(len(s["frames"]) for s in m["sequences"])
    print(f"wrote {len(m['sequences'])} sequences, {n} frames, to {args.out} (source commit {m['git_commit'][:12]})")


if __name__ == "__main__":
    main()
