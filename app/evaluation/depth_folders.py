"""The paper's depth protocol on C3VD-style folders (or synthetic procedures written by `lesionmap synth`,
read through the same folder layout): each folder is one video, whose linearly spaced frames the depth
engine reconstructs as one interval; predictions are written as `.npy` and scored beside two baselines
(a constant depth map and the photometric-only depth). See `lesionmap evaluate-depth`."""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def depth_engine(name: str | None) -> Any:
    from app.core.config import Settings, get_settings
    from app.engines.load import load_engine

    settings = get_settings() if name is None else Settings(depth_engine=name)
    return load_engine("depth", settings)


def evaluate_folders(folders: list[Path], out: Path, engine: Any, frames_per_video: int = 32,
                     save_baselines: bool = False, log=print, as_layer3: str | None = None) -> dict[str, Any]:
    """as_layer3: the engines get the frames as Layer 3 hands them over from a video (through the
    decoder's 4:2:0 and scaling): "source" at source size, "working" at the engine's working width
    with the camera scaled to match; None: the folder's frames as they are. Scoring is always at the
    folder's size."""
    from app.engines.depth.classical import PhotometricOnlyDepth
    from app.evaluation.depth import (
        DepthProtocol,
        constant_depth,
        eval_indices,
        fov_summary,
        frame_metrics,
        markdown_table,
        report,
    )
    from app.evaluation.depth_c3vd import export_synth, is_synth_dir, read_c3vd_folder
    from app.pipeline.assemble import LAYER3_INTERPOLATION
    from app.pipeline.fov import DEPTH_FOV_PARAMS, border_mask, fov_params_json
    from app.pipeline.local3d.intrinsics import default_intrinsics, scale_intrinsics
    from app.pipeline.video import as_decoded

    if as_layer3 not in (None, "source", "working"):
        raise ValueError(f"as_layer3 must be 'source', 'working' or None, got {as_layer3!r}")

    protocol = DepthProtocol(frames_per_video=frames_per_video)
    out.mkdir(parents=True, exist_ok=True)
    engine_name = engine.info()["name"]
    methods = {engine_name: engine, "photometric_only": PhotometricOnlyDepth()}
    per_method: dict[str, dict[str, list[dict[str, float]]]] = {m: {} for m in [*methods, "constant"]}
    videos_meta: dict[str, Any] = {}
    timings: dict[str, float] = {m: 0.0 for m in methods}
    names_seen: set[str] = set()
    for folder in folders:
        source = folder
        if is_synth_dir(folder):
            # Synthetic truth goes through the very same folder format and reader as C3VD.
            folder = export_synth(folder, out / "gt" / Path(folder).name, protocol.frames_per_video)
            log(f"{source}: synthetic procedure exported to {folder}")
        video = read_c3vd_folder(folder)
        name = video.name if video.name not in names_seen else f"{video.name}_{len(names_seen)}"
        names_seen.add(name)
        picks = eval_indices(video.n_frames, protocol.frames_per_video)
        frames = [video.frame(p) for p in picks]
        H, W = frames[0].shape[:2]
        K = video.intrinsics if video.intrinsics is not None else default_intrinsics(W, H)
        gts = [video.depth_mm(p) for p in picks]
        # One field of view per video (the scope does not change within it), from all its evaluated frames.
        fov = border_mask(frames) if len({f.shape for f in frames}) == 1 else None
        ref = len(frames) // 2
        videos_meta[name] = {"folder": str(source), "evaluated_folder": str(folder), "frames_total": video.n_frames,
                             "evaluated_frame_ids": [video.ids[p] for p in picks], "size": [W, H],
                             "intrinsics": K.tolist(), "intrinsics_source":
                             "intrinsics.json" if video.intrinsics is not None else "default_intrinsics",
                             "fov": fov_summary(fov)}
        given, given_K = frames, K
        if as_layer3 is not None:
            given = [as_decoded(f, engine.work_width if as_layer3 == "working" else None, LAYER3_INTERPOLATION)
                     for f in frames]
            given_K = scale_intrinsics(K, given[0].shape[1] / W)
            videos_meta[name]["engine_frame_size"] = [given[0].shape[1], given[0].shape[0]]
        for mname, eng in methods.items():
            t0 = time.perf_counter()
            res = eng.reconstruct(given, None, given_K, ref=ref, fov=fov)
            timings[mname] += time.perf_counter() - t0
            save_dir = out / name / ("depth" if mname == engine_name else f"depth_{mname}")
            if mname == engine_name or save_baselines:
                save_dir.mkdir(parents=True, exist_ok=True)
            rows = []
            for i, p in enumerate(picks):
                pred = res.depth_at(i, (W, H))
                if fov is not None:
                    pred[~fov] = np.nan
                if mname == engine_name or save_baselines:
                    np.save(save_dir / f"{video.ids[p]:04d}_pred.npy", pred.astype(np.float32))
                rows.append({"frame": video.ids[p], **frame_metrics(pred, gts[i][0], gts[i][1], protocol, fov)})
            per_method[mname][name] = rows
            if mname == engine_name:
                videos_meta[name]["engine_diagnostics"] = _plain(res.diagnostics)
        per_method["constant"][name] = [
            {"frame": video.ids[p], **frame_metrics(constant_depth((H, W)), g, v, protocol, fov)}
            for p, (g, v) in zip(picks, gts, strict=True)]
        log(f"{name}: {len(picks)} frames evaluated" + (
            f", FOV mask applied ({100 * videos_meta[name]['fov']['masked_fraction']:.1f} % of pixels masked)"
            if fov is not None else ""))
    rep = report(per_method, protocol)
    rep.update(engine=engine.info(), engine_params=_plain(getattr(engine, "params", None)), as_layer3=as_layer3,
               videos=videos_meta, seconds=timings, depth_files="<video>/depth/<frame id>_pred.npy",
               fov={"rule": "when a video's frames show a black scope border, only pixels inside the field of "
                            "view are scored, and predictions are NaN outside it (videos.<video>.fov)",
                    "invalid_outside": "NaN", "params": fov_params_json(DEPTH_FOV_PARAMS),
                    "videos_masked": sorted(n for n, v in videos_meta.items() if v["fov"]["applied"])},
               machine={"python": sys.version.split()[0], "platform": platform.platform()})
    (out / "metrics.json").write_text(json.dumps(rep, indent=1, default=_plain))
    md = [f"# Depth evaluation ({engine_name})", "",
          f"Protocol: {protocol.frames_per_video} linearly spaced frames per video, per-frame median scale "
          "alignment over valid GT pixels; a video's figure is the median over its frames; overall = mean "
          "of per-video medians. Baselines computed in the same run: `constant` (one depth everywhere) and "
          "`photometric_only` (the classical engine without multi-view).", "", _fov_lines(videos_meta),
          "", markdown_table(rep)]
    (out / "metrics.md").write_text("\n".join(md))
    return rep


def _fov_lines(videos: dict[str, Any]) -> str:
    masked = {n: v["fov"]["masked_fraction"] for n, v in videos.items() if v["fov"]["applied"]}
    if not masked:
        return "FOV mask: not applied (no video shows a black scope border); every valid pixel is scored."
    parts = ", ".join(f"{n} {100 * f:.1f} %" for n, f in masked.items())
    return (f"FOV mask applied: only pixels inside the scope's field of view are scored and the `.npy` "
            f"predictions are NaN outside it. Share of pixels masked: {parts}"
            + (f"; no border (unmasked): {', '.join(n for n in videos if n not in masked)}."
               if len(masked) < len(videos) else "."))


def _plain(x: Any) -> Any:
    if x is None:
        return None
    if hasattr(x, "as_dict"):
        return _plain(x.as_dict())
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float | int | str | bool):
        return x
    return str(x)
