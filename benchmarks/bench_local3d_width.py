"""Layer 3 per track at source size (before issue 31) against the depth engine's working width (now),
on the tracks of a run directory, alternating track by track in one process.

    lesionmap analyze video.mp4 --voc voc --out RUN
    python benchmarks/bench_local3d_width.py video.mp4 RUN [--tracks 35]

Printed per way: seconds decoding the chosen frames (`local3d_inputs`) and reconstructing them
(`reconstruct_track`, the default classical engine), summed over the tracks."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.config import Settings  # noqa: E402
from app.engines.load import load_engine  # noqa: E402
from app.pipeline.assemble import FrameBox, local3d_inputs  # noqa: E402
from app.pipeline.local3d import reconstruct_track  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video", type=Path)
    ap.add_argument("run", type=Path, help="a run directory of `lesionmap analyze` on that video")
    ap.add_argument("--tracks", type=int, default=35, help="the first this many tracks")
    args = ap.parse_args()
    settings = Settings()
    engine = load_engine("depth", settings)
    doc = json.loads((args.run / "tracks.json").read_text())
    totals = {"source size": [0.0, 0.0], f"working width ({engine.work_width})": [0.0, 0.0]}
    ways = list(zip(totals, (None, engine.work_width), strict=True))
    for track in doc["tracks"][:args.tracks]:
        masks_file = args.run / "masks" / f"track_{track['id']}.json"
        masks = json.loads(masks_file.read_text())["frames"] if masks_file.exists() else {}
        frames = [FrameBox(f["frame"], tuple(f["box"]), f["outside"], masks.get(str(f["frame"])))
                  for f in track["frames"]]
        if all(f.outside for f in frames):
            continue
        for name, width in ways:
            t0 = time.perf_counter()
            got = local3d_inputs(args.video, frames, track["representative"], settings.local3d_max_frames, width)
            t1 = time.perf_counter()
            reconstruct_track(got.frames, got.masks, got.intrinsics, engine, got.rep, got.indices)
            totals[name][0] += t1 - t0
            totals[name][1] += time.perf_counter() - t1
    for name, (decode, rebuild) in totals.items():
        print(f"{name:22s} decode {decode:6.1f} s  reconstruct {rebuild:6.1f} s  total {decode + rebuild:6.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
