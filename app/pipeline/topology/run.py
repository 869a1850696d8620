"""The Layer 1 entry point: one sequential decode, then map and localize from what it kept.

Per registry frame the decode loop keeps only compact features (dense RootSIFT bytes, a thumbnail,
ORB keypoints); frames themselves are dropped at once, so memory grows by a few kB per frame. The
per-procedure codebook is learnt after the pass, from the features of the whole procedure."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.engines.base import StreamingDescriptor
from app.pipeline import video
from app.pipeline.fov import FovMask, detect_fov
from app.pipeline.registry import FrameRegistry, RegistryBuilder, choose_stride
from app.pipeline.topology.calibrate import Calibration, calibrate
from app.pipeline.topology.geometry import KeyFeatures, OrbExtractor, count_inliers
from app.pipeline.topology.mapping import NodeMap, build_map
from app.pipeline.topology.params import TopologyParams
from app.pipeline.topology.pool import Packer
from app.pipeline.topology.result import TopologyResult
from app.pipeline.topology.variants import default_cut, relocalize

Progress = Callable[[float, str], None]


class TopologyCancelled(RuntimeError):
    """The job was cancelled between steps; nothing was written."""


class FeatureStore:
    """Per-registry-frame features collected during the decode (the only per-frame memory kept)."""

    def __init__(self, descriptor: Any, params: TopologyParams):
        self.descriptor = descriptor
        self.streaming = isinstance(descriptor, StreamingDescriptor)
        self.orb = OrbExtractor(params.geometry)
        self.local: list[Any] = []
        self.keys: list[KeyFeatures] = []
        # what is kept per frame goes into large blocks (pool.py), so that it goes back to the system
        # when dropped: the local features after the encoding, the keys with the store
        self._key_packer = Packer()
        self._local_packer = Packer()
        self._pending: list[np.ndarray] = []      # frames waiting for a batch (non-streaming engines)
        self._direct: list[np.ndarray] = []

    def add(self, rgb: np.ndarray, mask: np.ndarray) -> None:
        grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        self.keys.append(self._key_packer.pack(self.orb(grey, mask)))
        if self.streaming:
            self.local.append(self._local_packer.pack(self.descriptor.extract(rgb, mask)))
        else:
            self._pending.append(rgb)
            if len(self._pending) >= 32:
                self.flush(mask)

    def flush(self, mask: np.ndarray | None) -> None:
        if self._pending:
            self._direct.append(np.asarray(self.descriptor.describe(self._pending, mask), np.float32))
            self._pending = []

    def descriptors(self, mask: np.ndarray | None) -> np.ndarray:
        if self.streaming:
            if getattr(self.descriptor, "model", None) is None:
                self.descriptor.fit(self.local)
            out = self.descriptor.encode(self.local)
            self.local = []                        # the raw local features are no longer needed
            self._local_packer.release()
            return out
        self.flush(mask)
        return np.vstack(self._direct) if self._direct else np.zeros((0, 1), np.float32)


_cv2_threads_lock = threading.Lock()
_cv2_single: dict[str, int] = {"holders": 0, "saved": 0}


@contextlib.contextmanager
def single_threaded_opencv() -> Iterator[None]:
    """OpenCV single-threaded while any caller is inside; the process's own setting back after the last.

    cv2.setNumThreads is process-wide and the worker runs jobs in threads. Each run saving and
    restoring it alone let two overlapping runs leave the process at 1 thread for good (the second
    saved the first's 1 and restored it last), and turned OpenCV's pool back on under a run still
    decoding. Results do not depend on the thread count (tests/pipeline/topology/test_reproducible.py);
    the time does."""
    with _cv2_threads_lock:
        if _cv2_single["holders"] == 0:
            _cv2_single["saved"] = cv2.getNumThreads()
            cv2.setNumThreads(1)
        _cv2_single["holders"] += 1
    try:
        yield
    finally:
        with _cv2_threads_lock:
            _cv2_single["holders"] -= 1
            if _cv2_single["holders"] == 0:
                cv2.setNumThreads(_cv2_single["saved"])


def _check(cancelled: Callable[[], bool] | None, where: str) -> None:
    if cancelled is not None and cancelled():
        raise TopologyCancelled(f"topology cancelled during {where}")


def to_width(rgb: np.ndarray, width: int) -> np.ndarray:
    """A frame narrower than the working width, scaled up to it: every pixel size downstream (ORB's
    patch and edge margin, RANSAC's threshold, the FOV erosion) then means the same share of the view
    at any source resolution."""
    h, w = rgb.shape[:2]
    return cv2.resize(rgb, (width, max(2, round(h * width / w))), interpolation=cv2.INTER_LINEAR)


def decode_features(video_path: Path, params: TopologyParams, descriptor: Any,
                    progress: Progress | None = None, cancelled: Callable[[], bool] | None = None,
                    full_frames: video.FullFrameSink | None = None
                    ) -> tuple[FrameRegistry, FovMask, FeatureStore, int]:
    """The single sequential decode: registry, FOV mask (from the first frames), per-frame features.
    `full_frames` receives every registry frame at source size from the same decode (the viewer's
    frame pack)."""
    info = video.probe(Path(video_path))
    stride = params.stride or choose_stride(info.frame_count, params.long_procedure_frames)
    expected = max(1, -(-info.frame_count // stride))
    builder = RegistryBuilder(stride, info.fps)
    store = FeatureStore(descriptor, params)
    buffered: list[np.ndarray] = []
    fov: FovMask | None = None
    # closing: a cancel raised in the loop stops the decoder thread now, not when the generator is collected
    with contextlib.closing(video.prefetched(video.iter_decoded(Path(video_path), stride=stride,
                                                               width=params.work_width,
                                                               full=full_frames))) as frames:
        for frame in frames:
            if frame.rgb.shape[1] < params.work_width:
                frame = replace(frame, rgb=to_width(frame.rgb, params.work_width))
            r = builder.add(frame.index, frame.time_s, (frame.source_width, frame.source_height), frame.rgb.shape)
            if fov is None:
                buffered.append(frame.rgb)
                if len(buffered) < params.fov.sample_frames:
                    continue
                fov = detect_fov(buffered, params.fov)
                for rgb in buffered:
                    store.add(rgb, fov.mask)
                buffered = []
            else:
                store.add(frame.rgb, fov.mask)
            if r % 256 == 0:
                _check(cancelled, "decoding")
                if progress is not None:
                    progress(0.8 * min(r / expected, 1.0), f"decoded {r} of ~{expected} registry frames")
    if fov is None:
        if not buffered:
            raise video.VideoError("no frames decoded")
        fov = detect_fov(buffered, params.fov)
        for rgb in buffered:
            store.add(rgb, fov.mask)
    return builder.build(), fov, store, stride


def run_topology(video_path: Path, params: TopologyParams | None = None, descriptor: Any = None,
                 progress: Progress | None = None, cancelled: Callable[[], bool] | None = None,
                 full_frames: video.FullFrameSink | None = None) -> TopologyResult:
    """Registry, FOV mask, descriptors, forward-only mapping, all localization variants and revisits
    (`full_frames`: see decode_features)."""
    params = params or TopologyParams()
    if descriptor is None:
        from app.engines.descriptor.classical import ClassicalDescriptor
        descriptor = ClassicalDescriptor()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    # Per-frame OpenCV calls work on ~300-pixel images, where OpenCV's thread pool costs more than it
    # gives and competes with the decoder's threads; run them single-threaded for the decode loop.
    with single_threaded_opencv():
        registry, fov, store, _ = decode_features(video_path, params, descriptor, progress, cancelled, full_frames)
    timings["decode_and_features"] = time.perf_counter() - t0
    _check(cancelled, "descriptor encoding")

    t = time.perf_counter()
    if progress is not None:
        progress(0.8, "learning the codebook and encoding descriptors")
    descriptors = store.descriptors(fov.mask)
    timings["encode"] = time.perf_counter() - t
    _check(cancelled, "calibration")
    result = map_and_localize(registry, fov, descriptors, store.keys, params, descriptor.info(),
                              progress, cancelled)
    result.timings_s.update(timings)
    result.timings_s["total"] = time.perf_counter() - t0
    return result


def map_and_localize(registry: FrameRegistry, fov: FovMask, descriptors: np.ndarray,
                     keys: list[KeyFeatures], params: TopologyParams, descriptor_info: dict[str, Any],
                     progress: Progress | None = None, cancelled: Callable[[], bool] | None = None
                     ) -> TopologyResult:
    """Everything after the decode: calibration, mapping, cut, variants."""
    timings: dict[str, float] = {}
    t = time.perf_counter()
    inlier_cache: dict[tuple[int, int], int] = {}

    def inliers(i: int, ref: int) -> int:
        key = (i, ref)
        if key not in inlier_cache:
            inlier_cache[key] = count_inliers(keys[i], keys[ref], params.geometry)
        return inlier_cache[key]

    cal: Calibration = calibrate(descriptors, inliers, params.calibration, params.mapping.tau_s,
                                 params.min_inliers)
    params = replace(params.with_calibration(cal.tau_s, cal.sim_lo, cal.sim_hi, cal.max_skipped, cal.seq_step),
                     min_inliers=cal.min_inliers, revisit_gap=params.gap_for(cal.seq_step))
    timings["calibrate"] = time.perf_counter() - t
    _check(cancelled, "mapping")

    t = time.perf_counter()
    if progress is not None:
        progress(0.85, "forward-only mapping")
    checks = [0]

    def verify(i: int, ref: int) -> bool:
        checks[0] += 1
        return inliers(i, ref) >= params.min_inliers

    node_map: NodeMap = build_map(descriptors, verify, params.mapping)
    timings["mapping"] = time.perf_counter() - t
    timings["verifications"] = float(checks[0])
    _check(cancelled, "localization")

    t = time.perf_counter()
    if progress is not None:
        progress(0.92, "localizing frames against the entry map")
    if params.entry_cut_frame is not None:
        cut, source = registry.registry_index(params.entry_cut_frame), "physician"
    else:
        cut, source = default_cut(registry.size), "median"
    variants = relocalize(descriptors, node_map, cut, params.localization, params.revisit_gap)
    timings["localization"] = time.perf_counter() - t
    if progress is not None:
        progress(1.0, "topology done")
    return TopologyResult(registry, fov, params, cal, descriptor_info, descriptors, node_map, cut, source,
                          variants, timings)
