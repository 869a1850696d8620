"""Seeds a 45,000-frame procedure with a Layer 1 result and 32 tracks straight into a server's data
directory, for the UI's speed test: the video is real (small frames, so it is quick to write and every
frame can be served), the topology document, nodes, revisits and tracks are synthetic rows with the
shapes the stages write. Run as `python -m tests.browser.long_procedure VIDEO` with the server's
LESIONMAP_DATA_DIR; prints the procedure id. `... VIDEO FRAMES WxH [pack]` registers a plain video,
with the frame pack Layer 1 would write if `pack` is given."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import av
import numpy as np

FRAMES, SIZE, TRACKS, NODES = 45_000, (128, 96), 32, 450


def write_long_video(path: Path, frames: int = FRAMES, size: tuple[int, int] = SIZE, gop: int = 50) -> Path:
    width, height = size
    texture = np.random.default_rng(1).integers(0, 40, (height, width), dtype=np.uint8)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"preset": "ultrafast", "g": str(gop)}  # 50: a keyframe every 2 s, like clinical encodes
        rgb = np.zeros((height, width, 3), np.uint8)
        for i in range(frames):
            rgb[..., 0] = 120 + (i // 50) % 100 + texture  # some texture, so frames cost what real ones do
            rgb[..., 1] = 60 + texture
            rgb[:, :, 2] = 70
            rgb[:, (i * 3) % width] = 255
            for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def _assignments(rng: np.random.Generator) -> dict:
    frames = np.arange(FRAMES)
    half = FRAMES // 2
    # Insertion creates nodes in order; withdrawal walks back through them with noise and gaps.
    node = np.where(frames < half, frames * NODES // half, (FRAMES - 1 - frames) * NODES // half)
    node = np.clip(node + rng.integers(-3, 4, FRAMES), 0, NODES - 1)
    mass = np.round(rng.uniform(0.3, 1.0, FRAMES), 4)
    lost = rng.uniform(size=FRAMES) < 0.15
    return {"video_frame": frames.tolist(), "registry_index": frames.tolist(), "true_node": node.tolist(),
            "node": [None if m else int(n) for n, m in zip(node, lost, strict=True)],
            "mass": [0.0 if m else float(x) for x, m in zip(mass, lost, strict=True)]}


def register_video(video: Path, frames: int, size: tuple[int, int], name: str) -> int:
    """A procedure row for a video already written (no stages run), for frame-serving figures."""
    from sqlmodel import select

    from app.core.config import get_settings
    from app.core.db import session_scope
    from app.models import Procedure, User

    settings = get_settings()
    target = settings.data_dir / "videos" / video.name
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(video.read_bytes())
    with session_scope() as session:
        owner = session.exec(select(User)).first()
        procedure = Procedure(name=name, owner_id=owner.id, video_file=str(target.relative_to(settings.data_dir)),
                              original_filename=video.name, sha256=hashlib.sha256(target.read_bytes()).hexdigest(),
                              size_bytes=target.stat().st_size, fps=25.0, frame_count=frames, width=size[0],
                              height=size[1], codec="h264", stride=1, status="ready")
        session.add(procedure)
        session.flush()
        return procedure.id


def write_frame_pack(procedure_id: int) -> int:
    """The frame pack Layer 1's decode leaves (the same store method, decode and writer), without the
    rest of Layer 1; returns the frames packed."""
    from contextlib import closing

    from app.core.config import get_settings
    from app.pipeline.video import iter_decoded
    from app.stores.database import DatabaseStore

    store = DatabaseStore(get_settings(), procedure_id)
    with store.frame_pack() as writer, closing(iter_decoded(store.video_path(), width=64, full=writer)) as frames:
        for _ in frames:
            pass
    return writer.count


def seed(video: Path) -> int:
    from sqlmodel import select

    from app.core.config import get_settings
    from app.core.db import session_scope
    from app.models import Procedure, RevisitEvent, TopologyRun, TopoNode, Track, TrackFrameRow, User
    from app.services.artifacts import artifacts_of

    settings = get_settings()
    rng = np.random.default_rng(0)
    target = settings.data_dir / "videos" / "long45k.mp4"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(video.read_bytes())
    width, height = SIZE
    with session_scope() as session:
        owner = session.exec(select(User)).first()
        procedure = Procedure(name="45k-frame procedure (seeded)", owner_id=owner.id,
                              video_file=str(target.relative_to(settings.data_dir)), original_filename="long45k.mp4",
                              sha256=hashlib.sha256(target.read_bytes()).hexdigest(), size_bytes=target.stat().st_size,
                              fps=25.0, frame_count=FRAMES, width=width, height=height, codec="h264", stride=1,
                              status="ready")
        session.add(procedure)
        session.flush()
        pid = procedure.id
        art = artifacts_of(settings, procedure) / "topology"
        art.mkdir(parents=True, exist_ok=True)
        assign = _assignments(rng)
        true_node = assign.pop("true_node")
        events = sorted(f for f in rng.choice(np.arange(FRAMES // 2, FRAMES), 400, replace=False).tolist()
                        if assign["node"][f] is not None)[:300]
        summary = {"localized_fraction": 0.85, "events": len(events), "distinct_revisit_nodes": 120,
                   "max_gap": 9000, "queries": FRAMES}
        growth_x = np.linspace(0, FRAMES - 1, 2000).astype(int)
        doc = {"entry_cut": {"video_frame": FRAMES // 2, "registry_index": FRAMES // 2, "source": "median"},
               "node_growth": {"registry_index": growth_x.tolist(), "video_frame": growth_x.tolist(),
                               "nodes": np.minimum(NODES, growth_x * NODES // (FRAMES // 2)).tolist()},
               "variants": {"entry_tp050": {"map": "entry", "gate": 0.5, "summary": summary, "assignments": assign}}}
        (art / "topology.json").write_text(json.dumps(doc, separators=(",", ":")))
        session.add(TopologyRun(procedure_id=pid, schema_version="lesionmap.topology/1", descriptor_name="seeded",
                                descriptor_version="0", stride=1, registry_size=FRAMES, node_count=NODES,
                                reject_count=0, entry_cut_frame=FRAMES // 2, entry_cut_registry=FRAMES // 2,
                                cut_source="median", adopted_variant="entry_tp050", params={},
                                variant_table=[{"variant": "entry_tp050", **summary}],
                                artifact_dir=str(art.relative_to(settings.data_dir))))
        span = (FRAMES // 2) // NODES
        session.add_all(TopoNode(procedure_id=pid, node_id=n, first_frame=n * span, last_frame=n * span + span - 1,
                                 key_frame=n * span + span // 2, view_frames=[n * span + span // 2])
                        for n in range(NODES))
        session.add_all(RevisitEvent(procedure_id=pid, variant="entry_tp050", video_frame=f, registry_index=f,
                                     node_id=int(true_node[f]), gap=500) for f in events)
        flags = [[], ["blur"], ["local3d"], ["drift", "local3d"], ["washing"]]
        for k in range(TRACKS):
            first = int(rng.integers(0, FRAMES - 700))
            length = int(rng.integers(80, 600))
            track = Track(procedure_id=pid, first_frame=first, representative_frame=first + length // 2,
                          last_frame=first + length - 1, tracked_frames=length, source_width=width,
                          source_height=height, work_width=width, work_height=height,
                          quality={"flags": flags[k % len(flags)]}, nodes={"dominant_node": None},
                          ended={"forward": "seeded", "backward": "seeded"}, engine_name="seeded",
                          engine_version="0")
            session.add(track)
            session.flush()
            session.bulk_insert_mappings(TrackFrameRow, [
                {"track_id": track.id, "frame": f, "x0": 30.0, "y0": 20.0, "x1": 70.0, "y1": 60.0, "score": 0.9,
                 "outside": False, "mask_rle": None} for f in range(first, first + length)])
    return pid


if __name__ == "__main__":
    if len(sys.argv) > 2:  # VIDEO FRAMES WxH [pack]: register a plain video (with Layer 1's frame pack)
        w, h = (int(v) for v in sys.argv[3].split("x"))
        packed = sys.argv[4:] == ["pack"]
        pid = register_video(Path(sys.argv[1]), int(sys.argv[2]), (w, h),
                             f"{w}x{h} frames (seeded{', frame pack' if packed else ''})")
        if packed:
            write_frame_pack(pid)
        print(pid)
    else:
        print(seed(Path(sys.argv[1])))
