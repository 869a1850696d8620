"""A .viser scene file of one point cloud, written with viser's own scene serializer, and a reader.

File layout (viser >= 1.1): 8-byte little-endian size of the inner payload, then zstd of
[8-byte LE msgpack length][msgpack {durationSeconds, messages, viserVersion, binaryBufferLengths}]
[8-byte aligned binary buffers]. Arrays inside messages are placeholders pointing at those buffers.
viser is imported inside the functions: it starts threads and is only needed when writing."""

from __future__ import annotations

import contextlib
import io
import socket
from pathlib import Path
from typing import Any

import numpy as np

CLOUD_NAME = "/lesion/cloud"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serialize_cloud(points: np.ndarray, colors: np.ndarray, point_size: float | None = None,
                    name: str = CLOUD_NAME) -> bytes:
    """The .viser bytes of a scene holding one coloured point cloud (float32 positions)."""
    import viser

    points = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    colors = np.ascontiguousarray(colors, dtype=np.uint8).reshape(-1, 3)
    if point_size is None:
        # About a third of the typical spacing of a cloud with this many points and this extent.
        span = float(np.ptp(points, axis=0).max()) if len(points) else 1.0
        point_size = max(span / max(len(points), 1) ** (1 / 2) / 3.0, 1e-4)
    with contextlib.redirect_stdout(io.StringIO()):  # its start-up banner is noise in workers
        server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        # Points are in OpenCV camera coordinates (y down, z forward): show them the camera's way up.
        server.scene.set_up_direction("-y")
        server.scene.add_point_cloud(name, points=points, colors=colors, point_size=float(point_size),
                                     precision="float32")
        return server.get_scene_serializer().serialize()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def write_viser(path: str | Path, points: np.ndarray, colors: np.ndarray, **kwargs: Any) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(serialize_cloud(points, colors, **kwargs))
    return path


def read_viser(data: bytes | str | Path) -> dict[str, Any]:
    """Decode a .viser file: {'viserVersion', 'durationSeconds', 'messages': [(t, msg dict)],
    'buffers': [memoryview]}; used by tests and tools, not by the app."""
    import msgspec
    import zstandard

    if not isinstance(data, bytes | bytearray):
        data = Path(data).read_bytes()
    inner_size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=inner_size)
    if len(inner) != inner_size:
        raise ValueError(f".viser payload is {len(inner)} bytes, header says {inner_size}")
    mlen = int.from_bytes(inner[:8], "little")
    meta = msgspec.msgpack.decode(inner[8:8 + mlen])
    buffers, offset = [], 8 + mlen
    for n in meta.get("binaryBufferLengths", ()):
        offset = (offset + 7) // 8 * 8
        buffers.append(memoryview(inner)[offset:offset + n])
        offset += n
    meta["buffers"] = buffers
    return meta


def point_clouds(meta: dict[str, Any]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (points (N, 3), colors (N, 3)) of every PointCloudMessage in a decoded .viser file."""
    out = {}
    for _, msg in meta["messages"]:
        if not isinstance(msg, dict) or msg.get("type") != "PointCloudMessage":
            continue
        props = msg["props"]

        def arr(ref: dict[str, Any]) -> np.ndarray:
            return np.frombuffer(meta["buffers"][ref["__binary_index"]], dtype=np.dtype(ref["dtype"]))

        out[msg["name"]] = (arr(props["points"]).reshape(-1, 3), arr(props["colors"]).reshape(-1, 3))
    return out
