"""How long one track correction takes on a long procedure: re-propagation of the stretches beside a
new keyframe, then Layer 3 for that track and Layer 4 for the procedure, through the same pipeline
functions the `tracking.correct`, `local3d.track` and `identity` stages call (in this process, no
server or queue).

    python benchmarks/bench_correct_time.py VIDEO [--tracks 10] [--track-frames 300]

VIDEO: a long procedure (bench_procedure.py's 45,000-frame 1240x1080 render, for instance). Tracks are
made by prompting boxes at frames spread over the video (not timed); the correction moves one track's
box 10% of its width at a frame a fifth of the way along it. Printed beside it: the decode-only time of
the frames the re-propagation read, from the same file, in the same run."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.config import Settings  # noqa: E402
from app.engines.base import verifier_of  # noqa: E402
from app.engines.load import load_engine  # noqa: E402
from app.pipeline.assemble import FrameBox, identity_input, local3d_inputs  # noqa: E402
from app.pipeline.identity import IdentityParams, score_tracks  # noqa: E402
from app.pipeline.local3d import reconstruct_track  # noqa: E402
from app.pipeline.tracking import track_prompt  # noqa: E402
from app.pipeline.tracking.correct import Keyframe, repropagate  # noqa: E402
from app.pipeline.tracking.prompts import Prompt  # noqa: E402
from app.pipeline.video import VideoFrames  # noqa: E402


def _boxes(track):
    return [FrameBox(f.frame, f.box, f.outside, f.mask_rle) for f in track.frames]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video", type=Path)
    ap.add_argument("--tracks", type=int, default=10)
    ap.add_argument("--track-frames", type=int, default=300, help="frames each track may reach per direction")
    args = ap.parse_args()
    settings = Settings()
    tracker = load_engine("tracker", settings)
    with VideoFrames(args.video) as v:
        n, (w, h) = v.frame_count, v.source_size
    box = (w * 0.35, h * 0.35, w * 0.6, h * 0.6)
    tracks = [track_prompt(args.video, Prompt(frame=int(n * (i + 0.5) / args.tracks), box=box), tracker,
                           max_frames=args.track_frames) for i in range(args.tracks)]
    target = max(tracks, key=lambda t: len(t.tracked))
    tracked = [f for f in target.frames if not f.outside]
    at = tracked[len(tracked) // 5]
    dx = 0.1 * (at.box[2] - at.box[0])
    keys = [Keyframe(target.prompt.frame, target.prompt.box, "prompt"),
            Keyframe(at.frame, (at.box[0] + dx, at.box[1], at.box[2] + dx, at.box[3]))]
    print(f"# {args.video.name}: {n} frames {w}x{h}; {len(tracks)} tracks, the corrected one "
          f"{len(tracked)} tracked frames ({target.first}-{target.last}), keyframe at {at.frame}")

    t0 = time.perf_counter()
    with VideoFrames(args.video, tracker.work_width) as source:
        fixed = repropagate(source, tracker, target, keys, [at.frame], max_frames=args.track_frames)
    t_l2 = time.perf_counter() - t0
    lo, hi = min(f.frame for f in fixed.frames), max(f.frame for f in fixed.frames)
    t0 = time.perf_counter()
    with VideoFrames(args.video, tracker.work_width) as source:
        decoded = sum(1 for _ in source.frames(lo, hi + 1))
    t_decode = time.perf_counter() - t0

    depth = load_engine("depth", settings)
    t0 = time.perf_counter()
    got = local3d_inputs(args.video, _boxes(fixed), fixed.representative, settings.local3d_max_frames,
                         depth.work_width)
    reconstruct_track(got.frames, got.masks, got.intrinsics, depth, got.rep, got.indices)
    t_l3 = time.perf_counter() - t0

    embedder = load_engine("embedder", settings)
    tracks[tracks.index(target)] = fixed
    t0 = time.perf_counter()
    with VideoFrames(args.video) as video:
        inputs = [identity_input(video, i + 1, _boxes(t), t.representative, None, 1)
                  for i, t in enumerate(tracks) if t.tracked]
    pairs = score_tracks(inputs, embedder, IdentityParams.from_settings(settings), verifier_of(embedder), fps=25.0)
    t_l4 = time.perf_counter() - t0
    total = t_l2 + t_l3 + t_l4
    print(f"re-propagation (Layer 2)   {t_l2:7.2f} s  ({hi - lo + 1} frames in the stretches' span)")
    print(f"  decode only, same span    {t_decode:7.2f} s  ({decoded} frames at width {tracker.work_width})")
    print(f"Layer 3, this track        {t_l3:7.2f} s  ({len(got.frames)} frames)")
    print(f"Layer 4, the procedure     {t_l4:7.2f} s  ({len(inputs)} tracks, {len(pairs)} pairs)")
    print(f"total                      {total:7.2f} s  (target <= 10 s)")


if __name__ == "__main__":
    main()
