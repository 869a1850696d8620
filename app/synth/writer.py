"""Writing a procedure to disk: H.264 video, depth PNGs, REAL-Colon style VOC XML per frame,
truth arrays, the box table and the versioned manifest. See docs/synth-format.md."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from fractions import Fraction
from functools import partial
from pathlib import Path
from xml.sax.saxutils import escape

import av
import av.codec.context
import cv2
import numpy as np

from .config import SEGMENTS, SynthConfig
from .observations import lesion_observations, place_visits
from .path import withdrawal_steps
from .renderer import RenderedFrame, World, build_world, render_frame
from .truth import FORMAT, FORMAT_VERSION, Truth, load_truth

DEPTH_PATTERN = "{:06d}.png"
VOC_PATTERN = "{:06d}.xml"


class VideoWriter:
    """H.264 through PyAV/libx264 with one thread and fixed settings, so the bytes are reproducible."""

    def __init__(self, path: Path, cfg: SynthConfig):
        self.container = av.open(str(path), mode="w", options={"fflags": "+bitexact"})
        self.codec = "libx264"
        try:
            self.stream = self.container.add_stream("libx264", rate=Fraction(cfg.fps).limit_denominator(1001))
        except (av.error.FFmpegError, ValueError):   # no H.264 in this build: MPEG-4 part 2 instead
            self.codec = "mpeg4"
            self.stream = self.container.add_stream("mpeg4", rate=Fraction(cfg.fps).limit_denominator(1001))
        self.time_base = 1 / Fraction(cfg.fps).limit_denominator(1001)
        self.count = 0
        self.stream.time_base = self.time_base
        self.stream.width, self.stream.height = cfg.width, cfg.height
        self.stream.pix_fmt = "yuv420p"
        if self.codec == "libx264":
            # mbtree off: with it, x264 read uninitialised look-ahead memory on small frames (64x64)
            # and the bytes changed from run to run.
            self.stream.options = {"crf": str(cfg.crf), "preset": "medium", "threads": "1",
                                   "x264-params": "threads=1:lookahead-threads=1:sliced-threads=0:mbtree=0"}
        else:
            self.stream.options = {"qscale": "3"}
        self.stream.codec_context.thread_count = 1
        self.stream.codec_context.flags |= int(av.codec.context.Flags.bitexact)

    def write(self, rgb: np.ndarray) -> None:
        # Convert to 4:2:0 here, in our own copy: handing rgb24 to the encoder left the colour
        # conversion to swscale, whose output was not reproducible between runs.
        yuv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420)
        frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        # Explicit timestamps: rate control reads frame durations, so they must not be guessed.
        frame.pts = self.count
        frame.time_base = self.time_base
        self.count += 1
        for pkt in self.stream.encode(frame):
            self.container.mux(pkt)

    def close(self) -> None:
        for pkt in self.stream.encode():
            self.container.mux(pkt)
        self.container.close()


def voc_xml(cfg: SynthConfig, i: int, boxes) -> str:
    """One frame's annotation as REAL-Colon writes it: object name 'lesion', unique_id, bndbox."""
    objs = []
    for uid, (x0, y0, x1, y1) in boxes:
        objs.append(
            "  <object>\n    <name>lesion</name>\n"
            f"    <unique_id>{escape(uid)}</unique_id>\n"
            "    <pose>Unspecified</pose>\n    <truncated>0</truncated>\n    <difficult>0</difficult>\n"
            f"    <bndbox>\n      <xmin>{int(round(x0))}</xmin>\n      <ymin>{int(round(y0))}</ymin>\n"
            f"      <xmax>{int(round(x1))}</xmax>\n      <ymax>{int(round(y1))}</ymax>\n    </bndbox>\n"
            "  </object>\n")
    return ("<annotation>\n"
            f"  <folder>{escape(cfg.name)}_frames</folder>\n"
            f"  <filename>{escape(cfg.name)}_{i}.jpg</filename>\n"
            "  <source>\n    <database>lesionmap-synth</database>\n  </source>\n"
            f"  <size>\n    <width>{cfg.width}</width>\n    <height>{cfg.height}</height>\n"
            "    <depth>3</depth>\n  </size>\n"
            "  <segmented>0</segmented>\n" + "".join(objs) + "</annotation>\n")


def _frames(cfg: SynthConfig, world: World, make_world: Callable[[], World]):
    """Frames in order; with workers > 1 rendered in a process pool (same bytes as one process)."""
    if cfg.workers <= 1 or cfg.frames < 8:
        for i in range(cfg.frames):
            yield render_frame(world, i)
        return
    import multiprocessing as mp

    # spawn, not fork: a forked child inherits OpenCV's and OpenMP's thread-pool locks mid-use and
    # can hang; each spawned worker rebuilds the (deterministic) world from the config instead.
    ctx = mp.get_context("spawn")
    with ctx.Pool(cfg.workers, initializer=_init_worker, initargs=(make_world,)) as pool:
        yield from pool.imap(_render_in_worker, range(cfg.frames), chunksize=4)


_WORKER_WORLD: World | None = None


def _init_worker(make_world: Callable[[], World]) -> None:
    global _WORKER_WORLD
    _WORKER_WORLD = make_world()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cv2.setNumThreads(1)


def _render_in_worker(i: int) -> RenderedFrame:
    fr = render_frame(_WORKER_WORLD, i)
    fr.object_map = None       # not needed by the writer; keep the pipe light
    return fr


def generate(cfg: SynthConfig, out_dir: str | Path, make_world: Callable[[], World] | None = None) -> Truth:
    """Render the whole procedure into out_dir and return its Truth. `make_world` (picklable, for the
    render processes): a world other than build_world(cfg)'s, e.g. a second examination's."""
    if cfg.width % 2 or cfg.height % 2:
        raise ValueError("width and height must be even (H.264 4:2:0)")
    if cfg.frames < 2:
        raise ValueError("frames must be at least 2")
    out = Path(out_dir)
    (out / "depth").mkdir(parents=True, exist_ok=True)
    (out / "voc").mkdir(parents=True, exist_ok=True)
    # Rewriting a directory: frames of an earlier, longer run must not survive beside the new ones.
    for old in [*(out / "depth").glob("[0-9]*.png"), *(out / "voc").glob("[0-9]*.xml")]:
        old.unlink()
    make_world = make_world or partial(build_world, cfg)
    world = make_world()
    N = cfg.frames
    writer = VideoWriter(out / "video.mp4", cfg)
    boxes_all: list[list] = []
    pixel_counts: list[dict] = []
    flags = {k: np.zeros(N, bool) for k in ("blur", "fluid", "bubbles")}
    depth_max = 65535 / cfg.depth_scale
    try:
        for fr in _frames(cfg, world, make_world):
            i = fr.index
            writer.write(fr.rgb)
            d = np.round(np.clip(fr.depth, 0, depth_max) * cfg.depth_scale).astype(np.uint16)
            cv2.imwrite(str(out / "depth" / DEPTH_PATTERN.format(i)), d, [cv2.IMWRITE_PNG_COMPRESSION, 3])
            (out / "voc" / VOC_PATTERN.format(i)).write_text(voc_xml(cfg, i, fr.boxes))
            boxes_all.append([[u, *b] for u, b in fr.boxes])
            pixel_counts.append(fr.lesion_pixels)
            for k in fr.degradations:
                flags[k][i] = True
    finally:
        writer.close()
    path = world.path
    seg_idx = np.array([int(world.colon.segment_at(float(s))) for s in path.s], np.int8)
    np.savez_compressed(out / "truth.npz", poses=path.poses, arc_length=path.s, segment_index=seg_idx,
                        phase=path.phase.astype("U10"), fast=path.fast,
                        **{f"degraded_{k}": v for k, v in flags.items()})
    (out / "boxes.json").write_text(json.dumps({"box_convention": "x0,y0 = first pixel column,row; x1,y1 = last + 1",
                                                "frames": boxes_all, "lesion_pixels": pixel_counts}))
    cv2.imwrite(str(out / "fov_mask.png"), world.fov_mask.astype(np.uint8) * 255)
    manifest = build_manifest(cfg, world, boxes_all, seg_idx, flags, writer.codec)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return load_truth(out)


def build_manifest(cfg: SynthConfig, world, boxes_all, seg_idx, flags, codec: str) -> dict:
    path = world.path
    segs = [SEGMENTS[k] for k in seg_idx]
    lesion_ids = [les.unique_id for les in world.lesions]
    obs = lesion_observations([[(b[0], b[1:]) for b in fr] for fr in boxes_all], lesion_ids,
                              cfg.observation_gap_frames, path.phase)
    places = place_visits(path.s, cfg.place_bin_mm, segs)
    co_visible = sorted({tuple(sorted((a[0], b[0]))) for fr in boxes_all for a in fr for b in fr if a[0] < b[0]})
    colon = world.colon
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "video_id": cfg.name,
        "config": cfg.to_dict(),
        "video": {"file": "video.mp4", "codec": codec, "fps": cfg.fps, "frame_count": cfg.frames,
                  "width": cfg.width, "height": cfg.height},
        "camera": {"intrinsics": world.intrinsics.tolist(), "model": "pinhole",
                   "axes": "OpenCV: x right, y down, z forward (optical axis)",
                   "pose": "camera-to-world 4x4, millimetres", "pixel_centres": "integer coordinates"},
        "truth": {"arrays": "truth.npz", "boxes": "boxes.json", "voc_dir": "voc", "voc_pattern": VOC_PATTERN,
                  "fov_mask": "fov_mask.png",
                  "depth": {"dir": "depth", "pattern": DEPTH_PATTERN, "dtype": "uint16", "scale": cfg.depth_scale,
                            "unit": "mm", "meaning": "z along the optical axis; depth_mm = value / scale; 0 = none"}},
        "segments": {"names": list(SEGMENTS),
                     "bounds_mm": [float(x) for x in colon.segment_bounds],
                     "frame_counts": {n: int(np.sum(seg_idx == k)) for k, n in enumerate(SEGMENTS)}},
        "colon": {"length_mm": colon.length, "folds": len(colon.folds),
                  "radius_mm": {"min": float(colon.base_radius[:-50].min()) if len(colon.s) > 60 else float(colon.base_radius.min()),
                                "max": float(colon.base_radius.max())}},
        "path": {"insertion_end_frame": int(path.insertion_end),
                 "deepest_arc_length_mm": float(path.s.max()),
                 "phase_counts": {p: int(np.sum(path.phase == p)) for p in ("insertion", "withdrawal", "repass")},
                 "fast_frames": int(path.fast.sum()),
                 # Camera travel along the colon per frame, mm (|arc length change| to the next frame).
                 "withdrawal_mm_per_frame": _step_stats(withdrawal_steps(path.s)),
                 "insertion_mm_per_frame": _step_stats(np.abs(np.diff(path.s))[:path.insertion_end])},
        "degradations": {k: [int(i) for i in np.nonzero(v)[0]] for k, v in flags.items()},
        "lesions": [{**les.to_dict(), **obs[les.unique_id]} for les in world.lesions],
        "co_visible_lesions": [list(p) for p in co_visible],
        "places": {"bin_mm": cfg.place_bin_mm, "count": len(places),
                   "revisited": sum(1 for p in places if p["revisit_frames"]),
                   "list": places},
    }


def _step_stats(steps: np.ndarray) -> dict[str, float]:
    if len(steps) == 0:
        return {"mean": 0.0, "p95": 0.0, "max": 0.0}
    return {"mean": round(float(steps.mean()), 4), "p95": round(float(np.percentile(steps, 95)), 4),
            "max": round(float(steps.max()), 4)}
