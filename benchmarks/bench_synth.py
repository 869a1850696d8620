"""Synthetic procedure generator throughput: frames per second on this machine per image size,
rendering alone (in memory) and the whole writer (render + H.264 + depth PNG + VOC XML).

    python benchmarks/bench_synth.py [--frames 40] [--sizes 256x256,640x540,1240x1080] [--workers 1]

The colon is sized as for a 20,000-frame procedure (1.5 m), so the mesh and texture are full size;
the frames timed are spread over the whole path, insertion and withdrawal.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from dataclasses import replace


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames timed per size")
    ap.add_argument("--sizes", default="256x256,640x540,1240x1080")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()

    import numpy as np

    from app.synth import SynthConfig, build_world, generate, render_frame

    print(f"machine: {platform.machine()} {platform.processor() or ''} cores={os.cpu_count()} "
          f"python={platform.python_version()} numpy={np.__version__}")
    print("wall = elapsed time; cpu = this process's CPU time (on a shared machine wall can be far larger)")
    print(f"{'size':>10} {'world s':>8} {'render fps':>11} {'wall ms/fr':>11} {'cpu ms/fr':>10} "
          f"{'write fps':>10} {'write cpu ms/fr':>16} {'tris/frame':>10}")
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        cfg = SynthConfig(frames=20000, width=w, height=h, lesions=6, seed=1, workers=args.workers)
        t0 = time.perf_counter()
        world = build_world(cfg)
        t_world = time.perf_counter() - t0
        idx = np.linspace(0, cfg.frames - 1, args.frames).round().astype(int)
        render_frame(world, int(idx[0]))               # warm caches
        t0, c0 = time.perf_counter(), time.process_time()
        for i in idx:
            render_frame(world, int(i))
        t_render = (time.perf_counter() - t0) / len(idx)
        c_render = (time.process_time() - c0) / len(idx)
        from app.synth.renderer import _scene, rasterize
        sc = _scene(world, world.path.poses[idx[len(idx) // 2]], float(world.path.s[idx[len(idx) // 2]]))
        n_tris = len(rasterize(world, sc)[1])
        # The writer on a short clip of the same geometry (colon length fixed to the long one).
        short = replace(cfg, frames=args.frames, colon_length_mm=cfg.length_mm)
        build_world(short)                              # its world is built outside the timing
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), time.process_time()
            generate(short, tmp)
            t_write = (time.perf_counter() - t0) / args.frames
            c_write = (time.process_time() - c0) / args.frames
        print(f"{size:>10} {t_world:8.2f} {1 / t_render:11.2f} {1000 * t_render:11.1f} {1000 * c_render:10.1f} "
              f"{1 / t_write:10.2f} {1000 * c_write:16.1f} {n_tris:10d}")
    print("20,000 frames take 20000 / write fps seconds (divide by --workers on an idle machine).")


if __name__ == "__main__":
    main()
