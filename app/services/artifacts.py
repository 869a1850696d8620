"""Where a procedure's artifacts live: one folder per procedure, named by its `uid`, which dies with
the record (a row id may name another record one day; a uid never does). Every folder in it is named
here and nowhere else."""

from __future__ import annotations

from pathlib import Path

from app.core.config import Settings
from app.models import Procedure


def artifacts_of(settings: Settings, procedure: Procedure) -> Path:
    """The procedure's artifact folder; not created."""
    return settings.artifacts_dir / procedure.uid


def topology_dir(settings: Settings, procedure: Procedure) -> Path:
    """Layer 1's files (topology.json, descriptors, FOV mask)."""
    return artifacts_of(settings, procedure) / "topology"


def kept_tracks_dir(settings: Settings, procedure: Procedure) -> Path:
    """Where tracking part jobs leave their tracks for the join (shared by every worker)."""
    return artifacts_of(settings, procedure) / "tracking" / "parts"


def cloud_dir(settings: Settings, procedure: Procedure, track_id: int) -> Path:
    """Layer 3's files of one track (cloud.ply, cloud.viser, cloud.json)."""
    return artifacts_of(settings, procedure) / "local3d" / f"track_{track_id}"


def frame_cache(settings: Settings, procedure: Procedure) -> Path:
    """The browser's decoded frames (JPEG per width)."""
    return artifacts_of(settings, procedure) / "frames"


def evaluation_dir(settings: Settings, procedure: Procedure) -> Path:
    """The demo's evaluation against its synthetic ground truth (the Reports page)."""
    return artifacts_of(settings, procedure) / "evaluation"
