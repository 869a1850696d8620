"""The small arrays Layer 1 keeps per registry frame, packed into a few large blocks.

The decode keeps ~18 kB per registry frame (dense RootSIFT, ORB keypoints and descriptors, a thumbnail,
a ring spectrum) in five small arrays: 22,500 frames and ~0.4 GB on a 45,000-frame procedure. Each
small array came from the heap, between the frame's larger transient buffers; freed after the encoding
(the local features) or after the run (the keys), they left the heap full of free chunks it keeps, so
the process stayed as large as at the end of the decode for everything after it (localization, and in
a worker every later job). Blocks larger than glibc's largest mmap threshold (32 MiB) are mapped on
their own and go back to the system when the last view of them is dropped; pages a block never
reaches are never resident. The values are the arrays' values: a view into a block stands in for each."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

# above glibc's DEFAULT_MMAP_THRESHOLD_MAX (32 MiB on 64-bit), so every block is its own mapping
BLOCK_BYTES = 48 << 20


class RowPool:
    """Arrays of one dtype and trailing shape, any number of rows each, appended to large blocks; each
    comes back as a view of its rows."""

    def __init__(self, dtype: np.dtype, tail: tuple[int, ...], block_bytes: int = BLOCK_BYTES):
        self.dtype = np.dtype(dtype)
        self.tail = tuple(int(t) for t in tail)
        row_bytes = max(1, self.dtype.itemsize * int(np.prod(self.tail, dtype=np.int64)))
        self.block_rows = max(1, block_bytes // row_bytes)
        self._block: np.ndarray | None = None
        self._used = 0

    def keep(self, a: np.ndarray) -> np.ndarray:
        n = a.shape[0]
        if self._block is None or self._used + n > self._block.shape[0]:
            self._block = np.empty((max(self.block_rows, n), *self.tail), self.dtype)
            self._used = 0
        view = self._block[self._used:self._used + n]
        view[...] = a
        self._used += n
        return view


class Packer:
    """Copies the array fields of per-frame dataclasses (KeyFeatures, a descriptor's local features)
    into RowPools: one per field, dtype and trailing shape."""

    def __init__(self, block_bytes: int = BLOCK_BYTES):
        self.block_bytes = block_bytes
        self._pools: dict[tuple[str, str, tuple[int, ...]], RowPool] = {}

    def array(self, name: str, a: np.ndarray) -> np.ndarray:
        if a.ndim == 0 or a.dtype == object:
            return a
        key = (name, a.dtype.str, a.shape[1:])
        pool = self._pools.get(key)
        if pool is None:
            pool = self._pools[key] = RowPool(a.dtype, a.shape[1:], self.block_bytes)
        return pool.keep(a)

    def pack(self, item: T) -> T:
        """`item` with each array field a packed copy; anything but a dataclass instance comes back as it is."""
        if not dataclasses.is_dataclass(item) or isinstance(item, type):
            return item
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(item):
            v = getattr(item, f.name)
            if isinstance(v, np.ndarray):
                changes[f.name] = self.array(f.name, v)
        return dataclasses.replace(item, **changes) if changes else item

    def release(self) -> None:
        """Forget the blocks being filled: a block goes once no view of it is left."""
        self._pools = {}
