"""A server procedure written out as an `analyze`-style run directory, so that the evaluation (and
anyone with the files) can read the server's results the same way as a headless run's."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from sqlmodel import Session, select

from app.core.config import Settings
from app.models import LocalCloudRow, Procedure
from app.pipeline.record import config_hash
from app.services.artifacts import artifacts_of
from app.services.identity_state import current
from app.services.record import procedure_facts, tracks_of


def write_run_dir(session: Session, procedure: Procedure, settings: Settings, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    snapshot = settings.snapshot()
    (out / "config.json").write_text(json.dumps({"settings": snapshot, "hash": config_hash(snapshot)}))
    (out / "ingest.json").write_text(json.dumps(procedure_facts(procedure)))
    topology = artifacts_of(settings, procedure) / "topology"
    for name in ("topology.json", "descriptors.npz"):
        if (topology / name).is_file():
            shutil.copyfile(topology / name, out / name)
    tracks, _ = tracks_of(session, procedure.id)
    (out / "tracks.json").write_text(json.dumps({"stride": procedure.stride, "tracks": tracks}))
    clouds = [{"track_id": c.track_id, **c.summary, "ply": c.ply_file, "viser": c.viser_file}
              for c in session.exec(select(LocalCloudRow).where(LocalCloudRow.procedure_id == procedure.id)).all()]
    (out / "local3d.json").write_text(json.dumps({"clouds": clouds}))
    identity = current(session, procedure.id, settings)
    (out / "identity.json").write_text(json.dumps({
        "params": identity.params.to_dict(), "pairs": [p.to_dict() for p in identity.pairs],
        "lesions": [lesion.to_dict() for lesion in identity.clustering.lesions]}))
    return out
