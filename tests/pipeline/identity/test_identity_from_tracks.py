import numpy as np

from app.pipeline.identity.from_tracks import track_input
from app.pipeline.linking import FrameNodes
from app.pipeline.masks import rle_encode
from app.pipeline.prompts import Prompt
from app.pipeline.tracking import Track, TrackFrame


def test_layer2_track_becomes_identity_input_with_source_size_masks_and_nodes():
    work = np.zeros((50, 60), bool)
    work[10:30, 20:40] = True  # working size is half the source size
    frames = [TrackFrame(frame=f, box=(40.0, 20.0, 80.0, 60.0), score=0.9, outside=(f == 12),
                         mask_rle=None if f == 12 else rle_encode(work)) for f in range(10, 15)]
    track = Track(prompt=Prompt(frame=10, box=(40.0, 20.0, 80.0, 60.0)), frames=frames, first=10,
                  representative=11, last=14, quality={}, engine={}, work_size=(60, 50), source_size=(120, 100))
    rgb = {f: np.full((100, 120, 3), f, np.uint8) for f in (10, 11, 14)}
    nodes = FrameNodes(stride=1, mapping=np.arange(20) // 5, localized=np.full(20, -1), variant="entry_tp050")
    ti = track_input(7, track, rgb, nodes, entry_nodes=3)
    assert ti.track_id == 7 and ti.frames.tolist() == [10, 11, 12, 13, 14]
    assert ti.outside.tolist() == [False, False, True, False, False]
    assert [v.role for v in ti.views] == ["representative", "first", "last"]
    rep = ti.views[0]
    assert rep.frame == 11 and rep.crop.shape[2] == 3 and rep.mask.shape == rep.crop.shape[:2]
    assert rep.mask.sum() == 40 * 40  # the 20x20 working mask at source scale, inside the crop
    assert ti.nodes.tolist() == [2, 2, 2, 2, 2]
