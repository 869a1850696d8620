"""Layer 3 throughput: seconds per track (64-frame interval at 1240x1080 source, subsampled to the cap)
on this machine's cores, split into subsampling + engine + fusion + file writing, against a
decode-only baseline (decoding the same 64 frames from an H.264 file).

Workload: a synthetic procedure (app.synth). A lesion's visible interval is found from the truth
(workload selection only); its frames are rendered at 620x540 and upscaled x2 to 1240x1080 (the
engine works at 320 px wide, so the upscaled frames cost what real ones do); the lesion masks stand
in for Layer 2's tracker masks.

    python benchmarks/bench_geometry.py [--frames 64] [--cap 48] [--repeat 1]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np


def _workload(n: int, seed: int):
    from app.synth import SynthConfig, build_world, render_frame

    # speed="fast": the workload the recorded timings were taken on (at the realistic default 240
    # frames make a 60 mm stub of a colon, and the timings would no longer compare)
    base = SynthConfig(frames=240, width=160, height=144, lesions=3, seed=seed, speed="fast",
                       blur_share=0.0, fluid_share=0.0, bubbles_share=0.0)
    world = build_world(base)
    seen = [i for i in range(base.frames) if render_frame(world, i).boxes]
    start = seen[0] if seen else 0
    start = max(0, min(start, base.frames - n))
    big = build_world(replace(base, width=620, height=540))
    frames, masks = [], []
    for i in range(start, start + n):
        fr = render_frame(big, i)
        frames.append(cv2.resize(fr.rgb, (1240, 1080), interpolation=cv2.INTER_LINEAR))
        m = (fr.object_map > 0).astype(np.uint8)
        masks.append(cv2.resize(m, (1240, 1080), interpolation=cv2.INTER_NEAREST).astype(bool))
    from app.pipeline.local3d.intrinsics import scale_intrinsics

    K = scale_intrinsics(np.asarray(big.intrinsics, float), 2.0)
    return frames, masks, K, start


def _decode_only(frames: list[np.ndarray]) -> float:
    import av

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "v.mp4"
        with av.open(str(path), "w") as c:
            s = c.add_stream("libx264", rate=25)
            s.width, s.height, s.pix_fmt = 1240, 1080, "yuv420p"
            for f in frames:
                for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                    c.mux(p)
            for p in s.encode():
                c.mux(p)
        from app.pipeline.video import read_frames

        t = time.perf_counter()
        read_frames(path, range(len(frames)))
        return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--cap", type=int, default=48)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()

    from app.engines.depth.classical import ClassicalDepth
    from app.pipeline.local3d import reconstruct_track, subsample_interval

    t = time.perf_counter()
    frames, masks, K, start = _workload(args.frames, args.seed)
    t_render = time.perf_counter() - t
    t_decode = _decode_only(frames)
    engine = ClassicalDepth()
    rows = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        picks = subsample_interval(0, len(frames) - 1, args.cap, keep=(len(frames) // 2,))
        fr = [frames[i] for i in picks]
        ms = [masks[i] for i in picks]
        rep = picks.index(len(frames) // 2)
        t1 = time.perf_counter()
        cloud = reconstruct_track(fr, ms, K, engine, rep, frame_indices=[start + i for i in picks])
        t2 = time.perf_counter()
        with tempfile.TemporaryDirectory() as d:
            cloud.write_ply(Path(d) / "c.ply")
            cloud.write_viser(Path(d) / "c.viser")
        t3 = time.perf_counter()
        rows.append((t1 - t0, t2 - t1, t3 - t2, t3 - t0, cloud))
    cpu = os.cpu_count()
    aff = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cpu
    print(f"machine: {platform.processor() or platform.machine()}, {aff} usable cores (of {cpu}), "
          f"python {platform.python_version()}, opencv {cv2.__version__}, cv2 threads {cv2.getNumThreads()}")
    print(f"workload: {args.frames} frames 1240x1080 from synthetic seed {args.seed} (frames {start}.."
          f"{start + args.frames - 1}), cap {args.cap}; rendering it took {t_render:.1f} s (not counted)")
    print()
    print("| stage | seconds per track |")
    print("|---|---|")
    print(f"| decode-only baseline ({args.frames} frames, H.264) | {t_decode:.2f} |")
    sub, eng, write, total, cloud = min(rows, key=lambda r: r[3])
    print(f"| subsample ({len(picks)} frames) | {sub:.3f} |")
    print(f"| engine + fusion (reconstruct_track) | {eng:.2f} |")
    print(f"| write PLY + .viser | {write:.2f} |")
    print(f"| total (excluding decode) | {total:.2f} |")
    print()
    d = cloud.diagnostics
    print(f"cloud: {cloud.point_count} points, extent {cloud.extent:.3f} (relative), score {cloud.score:.3f}, "
          f"feasible {cloud.feasible}; registered {d.get('registered_fraction', 0):.2f}, pairs {d.get('pairs', 0)}")


if __name__ == "__main__":
    main()
