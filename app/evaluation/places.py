"""Layer 1 scored against a true place per frame (`places.json`: the independent renderer's format).

`places.json` = {"fps", "width", "height", "frames", "insertion_end", "z_mm": [...]}: z_mm[f] is the
scope tip's place along the tube (mm) at video frame f; frames insertion_end .. frames-1 are the
withdrawal. The measure (shared/reference/independent-l1/README.md), per variant and tolerance TOL:
- a node's z-range is [min, max] of z_mm over its view frames; the map is the variant's: entry maps
  hold the nodes whose first frame is at or before the entry cut, the full map every node;
- an assigned withdrawal frame is correct when its z_mm lies in [lo - TOL, hi + TOL] of its node;
- precision = correct / assigned; recall = correct / covered, where a withdrawal frame is covered
  when its z_mm lies within TOL of some map node's z-range;
- localized = assigned / withdrawal frames.
Only withdrawal query frames count (every registry frame is a query; at stride 2 half the frames)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Places:
    z_mm: np.ndarray            # (frames,) true place per video frame
    insertion_end: int          # first withdrawal frame
    fps: float
    size: tuple[int, int]       # (width, height) of the video the places belong to


def load_places(path: Path) -> Places:
    """`path`: a places.json or the folder that holds it."""
    path = Path(path)
    if path.is_dir():
        path = path / "places.json"
    doc = json.loads(path.read_text())
    z = np.asarray(doc["z_mm"], np.float64)
    if z.size != int(doc.get("frames", z.size)):
        raise ValueError(f"{path}: {z.size} z_mm values for {doc['frames']} frames")
    return Places(z, int(doc["insertion_end"]), float(doc.get("fps", 25.0)),
                  (int(doc.get("width", 0)), int(doc.get("height", 0))))


@dataclass
class PlaceScores:
    variant: str
    tolerance_mm: float
    withdrawal: int             # withdrawal query frames
    assigned: int
    covered: int
    correct: int
    precision: float
    recall: float
    localized: float            # assigned / withdrawal
    map_nodes: int
    events: int                 # the variant's revisit events (all queries)
    withdrawal_events: int      # ... of which on withdrawal frames

    def to_json(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def map_positions(doc: dict[str, Any], variant: str) -> list[int]:
    """Positions in doc["nodes"] of the variant's map (entry: first frame at or before the cut)."""
    if doc["variants"][variant]["map"] != "entry":
        return list(range(len(doc["nodes"])))
    cut = int(doc["entry_cut"]["video_frame"])
    return [i for i, n in enumerate(doc["nodes"]) if int(n["first_frame"]) <= cut]


def score_variant(doc: dict[str, Any], variant: str, places: Places, tolerance: float) -> PlaceScores:
    v = doc["variants"][variant]
    a = v["assignments"]
    frames = np.asarray(a["video_frame"], np.int64)
    node = np.array([-1 if n is None else int(n) for n in a["node"]], np.int64)
    z = places.z_mm
    if frames.size and frames.max() >= z.size:
        raise ValueError(f"assignments reach frame {int(frames.max())}, places cover {z.size} frames")
    keep = frames >= places.insertion_end
    frames, node = frames[keep], node[keep]
    q = z[frames]
    pos = map_positions(doc, variant)
    lo = np.array([z[doc["nodes"][i]["view_frames"]].min() for i in pos], np.float64)
    hi = np.array([z[doc["nodes"][i]["view_frames"]].max() for i in pos], np.float64)
    if pos:
        dist = np.maximum(0.0, np.maximum(lo[None, :] - q[:, None], q[:, None] - hi[None, :]))
        covered = (dist <= tolerance).any(axis=1)
    else:
        dist = np.zeros((q.size, 0))
        covered = np.zeros(q.size, bool)
    # node ids are positions in doc["nodes"] (consecutive from 0); an id outside the map is wrong
    col = {doc["nodes"][i]["id"]: k for k, i in enumerate(pos)}
    assigned = node >= 0
    correct = np.zeros(q.size, bool)
    for j in np.flatnonzero(assigned):
        k = col.get(int(node[j]))
        correct[j] = k is not None and dist[j, k] <= tolerance
    ev = v["revisit_events"]["video_frame"]
    n_assigned, n_covered, n_correct = int(assigned.sum()), int(covered.sum()), int(correct.sum())
    return PlaceScores(
        variant=variant, tolerance_mm=float(tolerance), withdrawal=int(q.size), assigned=n_assigned,
        covered=n_covered, correct=n_correct,
        precision=n_correct / n_assigned if n_assigned else float("nan"),
        recall=int((correct & covered).sum()) / n_covered if n_covered else float("nan"),
        localized=n_assigned / q.size if q.size else float("nan"), map_nodes=len(pos),
        events=len(ev), withdrawal_events=int(sum(1 for f in ev if f >= places.insertion_end)))


def score_places(doc: dict[str, Any], places: Places, tolerances: tuple[float, ...] = (10.0, 20.0)
                 ) -> list[PlaceScores]:
    """Every variant of a topology.json document at every tolerance."""
    return [score_variant(doc, name, places, tol) for name in doc["variants"] for tol in tolerances]


def format_place_table(rows: list[PlaceScores]) -> str:
    cols = ("variant", "tolerance_mm", "precision", "recall", "localized", "assigned", "withdrawal",
            "covered", "map_nodes", "events", "withdrawal_events")
    lines = [" | ".join(cols)]
    for r in rows:
        d = r.to_json()
        lines.append(" | ".join(str(d[c]) for c in cols))
    return "\n".join(lines)


def rescaled_copy(folder: Path, size: tuple[int, int], cache: Path) -> Path:
    """A copy of `folder` (video.mp4 + places.json) with the video rescaled to `size` (w, h), written
    once under `cache` and reused: the same procedure at another resolution, places unchanged."""
    from types import SimpleNamespace

    import cv2

    from app.pipeline import video
    from app.synth.writer import VideoWriter

    folder = Path(folder)
    w, h = size
    out = Path(cache) / f"{folder.resolve().name}_{w}x{h}"
    target = out / "video.mp4"
    if target.exists() and (out / "places.json").exists():
        return out
    out.mkdir(parents=True, exist_ok=True)
    info = video.probe(folder / "video.mp4")
    partial = out / "video.partial.mp4"
    # the writer app.synth uses (libx264, fixed settings): reproducible bytes, a near-lossless crf
    writer = VideoWriter(partial, SimpleNamespace(fps=info.fps, width=w, height=h, crf=18))
    for _, rgb in video.iter_frames(folder / "video.mp4"):
        writer.write(cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA))
    writer.close()
    (out / "places.json").write_text((folder / "places.json").read_text())
    partial.rename(target)
    return out
