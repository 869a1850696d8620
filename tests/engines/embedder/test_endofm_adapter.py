import numpy as np
import pytest

from app.engines.embedder.endofm_adapter import EndoFMEmbedder, build_timesformer
from app.engines.load import EngineUnavailable

torch = pytest.importorskip("torch")


def tiny_checkpoint(path, dim=24, depth=2, frames=2):
    torch.manual_seed(0)
    model = build_timesformer(embed_dim=dim, depth=depth, num_heads=12, img_size=32, patch_size=16,
                              num_frames=frames)
    for p in model.parameters():  # zeros (cls/pos/time) would make every embedding alike
        torch.nn.init.normal_(p, std=0.2)
    state = {f"backbone.{k}": v for k, v in model.state_dict().items()}
    state["head.weight"] = torch.zeros(5, dim)  # classifier heads are ignored
    torch.save({"teacher": state, "epoch": 3}, path)
    return model


def test_loads_a_local_checkpoint_reading_its_architecture(tmp_path):
    ckpt = tmp_path / "endofm_tiny.pth"
    tiny_checkpoint(ckpt)
    emb = EndoFMEmbedder(checkpoint=ckpt, device="cpu")
    assert (emb.dim, emb.img_size, emb.num_frames) == (24, 32, 2)
    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (50, 40, 3), dtype=np.uint8)
    b = rng.integers(0, 255, (30, 60, 3), dtype=np.uint8)
    out = emb.embed([a, b, a.copy()])
    assert out.shape == (3, 24) and out.dtype == np.float32
    assert np.allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    assert np.allclose(out[0], out[2], atol=1e-6)
    assert not np.allclose(out[0], out[1], atol=1e-3)
    assert emb.info()["checkpoint"] == str(ckpt)


def test_unavailable_without_a_usable_checkpoint_says_why(tmp_path):
    with pytest.raises(EngineUnavailable, match="LESIONMAP_ENDOFM_CHECKPOINT"):
        EndoFMEmbedder(checkpoint=None)
    with pytest.raises(EngineUnavailable, match="not a file"):
        EndoFMEmbedder(checkpoint=tmp_path / "missing.pth")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(EngineUnavailable, match="cannot read"):
        EndoFMEmbedder(checkpoint=junk)
    other = tmp_path / "other.pth"
    torch.save({"conv.weight": torch.zeros(3)}, other)
    with pytest.raises(EngineUnavailable, match="not a TimeSformer"):
        EndoFMEmbedder(checkpoint=other)
