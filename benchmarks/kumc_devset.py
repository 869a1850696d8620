"""Layer 2's second real development set: a continuous KUMC polyp clip with a box on every frame.

    python benchmarks/kumc_devset.py --git-dir DIR [--out ~/.cache/lesionmap/kumc-dev]

DIR is a bare git copy of the public repository `noormind-ai/polyp-detection` (a mirror:
`fatisati/polyp-detection`). It carries `frontend/public/demos/test_polyp_seq1.mp4` (53 consecutive
frames of one KUMC sequence, 560x480, 25 fps) and `frontend/public/demos/gt/test_polyp_seq1_gt.json`
(`{"width", "height", "frames": [[{"bbox": [x1, y1, x2, y2]}, ...], ...]}`, one list per frame).
Only that clip is read; the repository's other clips are left alone.

Frames 0-7 show two polyps: A (`frames[i][0]`, lower left) stays in view through frame 52 and grows
as the scope approaches; B (`frames[i][1]`) leaves through the top edge after frame 7. The repository
states no licence, so the set is written outside the git tree: OUT/NNN.png (the decoded frames) and
OUT/manifest.json with the source commit and each lesion's box per frame (null where it is out of view).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import cv2

VIDEO = "frontend/public/demos/test_polyp_seq1.mp4"
BOXES = "frontend/public/demos/gt/test_polyp_seq1_gt.json"
LESIONS = ("A", "B")  # by their order in each frame's list, which the file keeps
DEFAULT_OUT = Path.home() / ".cache" / "lesionmap" / "kumc-dev"


def _blob(git_dir: Path, path: str) -> bytes:
    return subprocess.run(["git", f"--git-dir={git_dir}", "show", f"HEAD:{path}"], check=True,
                          capture_output=True).stdout


def build(git_dir: Path, out: Path) -> dict:
    commit = subprocess.run(["git", f"--git-dir={git_dir}", "rev-parse", "HEAD"], check=True,
                            capture_output=True, text=True).stdout.strip()
    gt = json.loads(_blob(git_dir, BOXES))
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "clip.mp4"
        video.write_bytes(_blob(git_dir, VIDEO))
        cap = cv2.VideoCapture(str(video))
        images = []
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            name = f"{len(images):03d}.png"
            cv2.imwrite(str(out / name), bgr)
            images.append(name)
        cap.release()
    if len(images) != len(gt["frames"]):
        raise SystemExit(f"{len(images)} frames decoded but {len(gt['frames'])} boxed: not the expected clip")
    frames = [{"image": name, "boxes": {lesion: (boxes[k]["bbox"] if k < len(boxes) else None)
                                        for k, lesion in enumerate(LESIONS)}}
              for name, boxes in zip(images, gt["frames"], strict=True)]
    manifest = {"source": "KUMC polyp video set, via noormind-ai/polyp-detection (no licence stated)",
                "git_commit": commit, "video": VIDEO, "size": [gt["width"], gt["height"]],
                "lesions": list(LESIONS), "frames": frames}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--git-dir", type=Path, required=True, help="bare git copy of the source repository")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    args = ap.parse_args()
    m = build(args.git_dir, args.out)
    print(f"wrote {len(m['frames'])} frames, lesions {', '.join(m['lesions'])}, to {args.out} "
          f"(source commit {m['git_commit'][:12]})")


if __name__ == "__main__":
    main()
