"""Where a procedure's artifacts live: one folder per procedure, named by its `uid`, which dies with
the record (a row id may name another record one day; a uid never does)."""

from __future__ import annotations

from pathlib import Path

from app.core.config import Settings
from app.models import Procedure


def artifacts_of(settings: Settings, procedure: Procedure) -> Path:
    """The procedure's artifact folder (topology, local 3D, frame cache, evaluation); not created."""
    return settings.artifacts_dir / procedure.uid
