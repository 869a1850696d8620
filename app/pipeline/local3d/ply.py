"""Binary little-endian PLY: x, y, z float32 + red, green, blue uint8 (+ optional confidence float32).

The header says the scale is relative, because a monocular reconstruction has no metric scale and
a reader must not take the numbers for millimetres."""

from __future__ import annotations

from pathlib import Path

import numpy as np

SCALE_COMMENT = "scale relative (monocular; median lesion depth in the representative frame = 1.0, not mm)"


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray,
              confidence: np.ndarray | None = None, comments: list[str] | None = None) -> Path:
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    if len(points) != len(colors):
        raise ValueError(f"{len(points)} points but {len(colors)} colours")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if confidence is not None:
        confidence = np.asarray(confidence, dtype=np.float32).reshape(-1)
        if len(confidence) != len(points):
            raise ValueError(f"{len(points)} points but {len(confidence)} confidences")
        fields.append(("confidence", "<f4"))
    rows = np.empty(len(points), dtype=fields)
    rows["x"], rows["y"], rows["z"] = points[:, 0], points[:, 1], points[:, 2]
    rows["red"], rows["green"], rows["blue"] = colors[:, 0], colors[:, 1], colors[:, 2]
    if confidence is not None:
        rows["confidence"] = confidence
    header = ["ply", "format binary_little_endian 1.0", f"comment {SCALE_COMMENT}"]
    header += [f"comment {c}" for c in (comments or [])]
    header += [f"element vertex {len(points)}",
               "property float x", "property float y", "property float z",
               "property uchar red", "property uchar green", "property uchar blue"]
    if confidence is not None:
        header.append("property float confidence")
    header.append("end_header")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(rows.tobytes())
    return path
