"""Any registry frames of a procedure at source size, in RGB, for a stage that looks at a few hundred
frames spread over the whole video (the sightings search): from the frame pack where Layer 1 wrote
one, each a file read and a JPEG decode, else decoded from the video. A spread frame decoded from the
video costs a seek and every frame since its keyframe (libx264 places them up to 250 frames apart)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from app.media.frame_pack import packed_frame
from app.pipeline.proposals.search import FrameSource
from app.pipeline.video import VideoFrames


@contextmanager
def frames_from(video: Path, pack: Path | None, stride: int) -> Iterator[FrameSource]:
    with VideoFrames(video) as decoder:
        def read(wanted: Sequence[int]) -> Iterator[tuple[int, np.ndarray]]:
            missing = []
            for frame in sorted({int(f) for f in wanted}):
                jpeg = None if pack is None else packed_frame(pack, frame, stride)
                if jpeg is None:
                    missing.append(frame)
                    continue
                bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
                yield frame, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            yield from decoder.pick(missing)

        yield read
