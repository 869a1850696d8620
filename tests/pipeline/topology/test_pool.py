from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.pipeline.topology.geometry import KeyFeatures
from app.pipeline.topology.pool import Packer, RowPool


def test_packed_arrays_hold_the_same_values_in_shared_blocks():
    rng = np.random.default_rng(0)
    packer = Packer()
    given = [KeyFeatures(rng.normal(size=(n, 2)).astype(np.float16), rng.integers(0, 256, (n, 32), dtype=np.uint8))
             for n in (5, 0, 300, 17)]
    packed = [packer.pack(k) for k in given]
    for a, b in zip(given, packed, strict=True):
        assert isinstance(b, KeyFeatures)
        for x, y in ((a.xy, b.xy), (a.desc, b.desc)):
            assert y.dtype == x.dtype and y.shape == x.shape and np.array_equal(x, y)
            assert y.flags.c_contiguous     # OpenCV's matcher takes the rows as they are
    # views of one block per field, not arrays of their own
    assert packed[0].desc.base is packed[2].desc.base is packed[3].desc.base
    assert packed[0].xy.base is not packed[0].desc.base
    packed[2].desc[0, 0] ^= 1                # a copy: the frame's own array is not the block
    assert given[2].desc[0, 0] != packed[2].desc[0, 0]


def test_a_full_block_starts_another_and_one_larger_than_a_block_gets_its_own():
    pool = RowPool(np.uint8, (4,), block_bytes=40)          # 10 rows a block
    a = pool.keep(np.full((6, 4), 1, np.uint8))
    b = pool.keep(np.full((6, 4), 2, np.uint8))             # does not fit after a: a new block
    c = pool.keep(np.full((25, 4), 3, np.uint8))            # larger than a block
    assert a.base is not b.base and c.shape == (25, 4)
    assert (a == 1).all() and (b == 2).all() and (c == 3).all()


def test_one_dimensional_fields_and_things_that_are_not_dataclasses():
    @dataclass
    class Local:
        sift: np.ndarray
        thumb: np.ndarray
        polar: np.ndarray | None = None

    packer = Packer()
    item = Local(np.arange(256, dtype=np.uint8).reshape(2, 128), np.linspace(-1, 1, 7).astype(np.float16))
    out = packer.pack(item)
    assert out.polar is None and np.array_equal(out.sift, item.sift) and np.array_equal(out.thumb, item.thumb)
    assert out.thumb.dtype == np.float16 and out.thumb.base is not None
    raw = np.zeros(3)
    assert packer.pack(raw) is raw and packer.pack(Local) is Local
