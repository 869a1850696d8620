"""The shipped NanoTrack v2 model: where its two ONNX files are, that they are the files we shipped,
and OpenCV's TrackerNano built from them.

The files (Apache 2.0, provenance in nanotrack_v2/NOTICE) travel inside the package, so a fresh clone
tracks with them and nothing is downloaded. A checksum is checked on the first load in a process: a
truncated copy or a different model would otherwise load and track badly without a word."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from app.core.hashing import sha256_of

SHIPPED_DIR = Path(__file__).resolve().parent / "nanotrack_v2"
FILES = {
    "backbone": ("nanotrack_backbone_sim.onnx", "530bdd0cd00f19afab79a863e71ba71e3312395a5dc9151af675082bdaaa2fc4"),
    "neckhead": ("nanotrack_head_sim.onnx", "0d8c0637be849f092cc7236cae02e55c8b9455ebe37ba50601d6115db4247cd9"),
}
FALLBACK = "set LESIONMAP_TRACKER_ENGINE=classical to track without it"


class ModelFileError(RuntimeError):
    pass


@lru_cache(maxsize=8)
def verified_files(model_dir: Path) -> dict[str, str]:
    """{"backbone": path, "neckhead": path} once both files exist and match their SHA-256."""
    out = {}
    for part, (name, expected) in FILES.items():
        path = Path(model_dir) / name
        if not path.is_file():
            raise ModelFileError(f"NanoTrack model file {path} is missing (LESIONMAP_NANOTRACK_DIR names its "
                                 f"folder, default {SHIPPED_DIR}); {FALLBACK}")
        actual = sha256_of(path)
        if actual != expected:
            raise ModelFileError(f"NanoTrack model file {path} is damaged or not the shipped model (SHA-256 "
                                 f"{actual[:16]}..., expected {expected[:16]}...); restore it from the "
                                 f"repository, or {FALLBACK}")
        out[part] = str(path)
    return out


def create_tracker(model_dir: Path):
    """A fresh cv2.TrackerNano on the verified files (one per masklet: it holds one target)."""
    import cv2  # the settings check verifies the files without loading OpenCV

    files = verified_files(Path(model_dir))
    params = cv2.TrackerNano_Params()
    params.backbone, params.neckhead = files["backbone"], files["neckhead"]
    try:
        return cv2.TrackerNano.create(params)
    except cv2.error as exc:  # the checksum passed, so this OpenCV cannot run the model
        raise ModelFileError(f"OpenCV {cv2.__version__} could not load the NanoTrack model in {model_dir}: "
                             f"{exc}; {FALLBACK}") from exc
