"""Which engines exist per role, where each lives, and which settings field holds its checkpoint.

Kept import-free so that settings can be validated without loading torch or OpenCV."""

from __future__ import annotations

# role -> engine name -> (import path "module:Class", checkpoint settings field or None)
ENGINES: dict[str, dict[str, tuple[str, str | None]]] = {
    "descriptor": {
        "classical": ("app.engines.descriptor.classical:ClassicalDescriptor", None),
        "netvlad": ("app.engines.descriptor.netvlad:NetVLADDescriptor", "netvlad_checkpoint"),
    },
    "tracker": {
        "nanotrack": ("app.engines.tracker.nanotrack:NanoTracker", None),  # its model ships in the package
        "classical": ("app.engines.tracker.classical:ClassicalTracker", None),
        "sam2": ("app.engines.tracker.sam2_adapter:SAM2Tracker", "sam2_checkpoint"),
    },
    "depth": {
        "classical": ("app.engines.depth.classical:ClassicalDepth", None),
        "vggt": ("app.engines.depth.vggt_adapter:VGGTDepth", "vggt_checkpoint"),
        "endo3r": ("app.engines.depth.endo3r_adapter:Endo3RDepth", "endo3r_checkpoint"),
    },
    "embedder": {
        "classical": ("app.engines.embedder.classical:ClassicalEmbedder", None),
        "endofm": ("app.engines.embedder.endofm_adapter:EndoFMEmbedder", "endofm_checkpoint"),
    },
}


def checkpoint_field(role: str, name: str) -> str | None:
    return ENGINES[role][name][1]

# Further settings fields some engines take, as constructor keyword -> settings field.
ENGINE_OPTIONS: dict[tuple[str, str], dict[str, str]] = {
    ("tracker", "sam2"): {"config": "sam2_config"},
    ("tracker", "nanotrack"): {"model_dir": "nanotrack_dir"},
}
