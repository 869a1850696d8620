from __future__ import annotations

import numpy as np
import pytest

from app.engines.descriptor.netvlad import NetVLADDescriptor


def test_without_a_checkpoint_it_says_what_is_missing(tmp_path):
    with pytest.raises(FileNotFoundError, match="LESIONMAP_NETVLAD_CHECKPOINT"):
        NetVLADDescriptor(checkpoint=None)
    with pytest.raises(FileNotFoundError):
        NetVLADDescriptor(checkpoint=tmp_path / "missing.pt")


def test_a_local_torchscript_checkpoint_gives_unit_descriptors(tmp_path):
    torch = pytest.importorskip("torch")

    class Tiny(torch.nn.Module):
        def forward(self, x):
            return torch.nn.functional.adaptive_avg_pool2d(x, 4).flatten(1)

    path = tmp_path / "tiny.pt"
    torch.jit.script(Tiny()).save(str(path))
    d = NetVLADDescriptor(checkpoint=path, device="cpu", input_size=(64, 48))
    frames = [np.random.default_rng(i).integers(0, 255, (60, 80, 3), dtype=np.uint8) for i in range(3)]
    out = d.describe(frames, np.ones((60, 80), bool))
    assert out.shape == (3, 48)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    assert d.info()["checkpoint"] == str(path)
