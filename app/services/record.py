"""The lesion record of a procedure, from the database (API export and `lesionmap export`)."""

from __future__ import annotations

import base64
from datetime import UTC, datetime
from typing import Any, Literal

from sqlmodel import Session, col, select

from app import __version__
from app.core.config import Settings
from app.core.fields import utc_iso
from app.media.thumbnails import frame_outline
from app.models import (
    Job,
    JobStatus,
    LocalCloudRow,
    Procedure,
    RegistryFrame,
    TrackFrameRow,
)
from app.pipeline.record import build_record, config_hash
from app.services.identity_state import current, decision_log
from app.stores.database import DatabaseStore, procedure_facts, tracks_of

Images = Literal["none", "url", "datauri"]
ROLES = {"descriptor": "topology", "tracker": "tracking", "depth": "local3d", "embedder": "identity"}


def _image(settings: Settings, procedure: Procedure, track_id: int, row: TrackFrameRow, mode: Images) -> str | None:
    if mode == "none":
        return None
    if mode == "url":
        return f"/api/tracks/{track_id}/outline/{row.frame}.jpg"
    data = frame_outline(settings.data_dir / procedure.video_file, row.frame, (row.x0, row.y0, row.x1, row.y1),
                         row.mask_rle)
    return "data:image/jpeg;base64," + base64.b64encode(data).decode()


def _provenance(session: Session, procedure: Procedure, settings: Settings) -> dict[str, Any]:
    # a link to an earlier examination is the patient's record, not this procedure's: it leaves this one as it was
    jobs = session.exec(select(Job).where(Job.procedure_id == procedure.id, Job.status == JobStatus.done,
                                          Job.stage != "cross_exam").order_by(Job.id)).all()
    latest = {job.stage: job for job in jobs}
    engines = {role: ({"name": latest[stage].engine_name, "version": latest[stage].engine_version or ""}
                      if stage in latest and latest[stage].engine_name else None)
               for role, stage in ROLES.items()}
    snapshot = settings.snapshot()
    return {
        "run_id": f"procedure-{procedure.id}-job-{jobs[-1].id if jobs else 0}",
        "source": "server",
        "config": snapshot,
        "config_hash": config_hash(snapshot),
        "engines": engines,
        "code_version": __version__,
        "created_at": utc_iso(datetime.now(UTC)),
        "started_at": utc_iso(procedure.created_at),
        "stage_times": {j.stage: {"started": utc_iso(j.started_at) if j.started_at else None,
                                  "finished": utc_iso(j.finished_at) if j.finished_at else None}
                        for j in latest.values()},
    }


def record_for(session: Session, procedure: Procedure, settings: Settings, images: Images = "url") -> dict[str, Any]:
    topology = DatabaseStore(settings, procedure.id).topology()
    tracks, rep_rows = tracks_of(session, procedure.id)
    # The facts as LocalCloud.summary() gave them (rounded), as `analyze` reads them from local3d.json.
    clouds = {c.track_id: {"ply": f"/api/tracks/{c.track_id}/local3d/cloud.ply",
                           "viser": f"/api/tracks/{c.track_id}/local3d/cloud.viser",
                           **{k: c.summary[k] for k in ("point_count", "extent", "score", "feasible")}}
              for c in session.exec(select(LocalCloudRow).where(LocalCloudRow.procedure_id == procedure.id)).all()}
    identity = current(session, procedure.id, settings)
    decisions = [{"a": d.a, "b": d.b, "a_key": d.a_key, "b_key": d.b_key, "action": d.action, "user": d.user,
                  "time": utc_iso(d.at), "note": d.note, "stale": d.stale,
                  "track_changed": d.track_changed}
                 for d in decision_log(session, procedure.id)]
    frames = sorted({f for t in tracks for f in (t["first"], t["last"]) if f is not None})
    stamps = dict(session.exec(select(RegistryFrame.video_frame, RegistryFrame.timestamp_s).where(
        RegistryFrame.procedure_id == procedure.id, col(RegistryFrame.video_frame).in_(frames))).all())
    return build_record(
        procedure=procedure_facts(procedure), provenance=_provenance(session, procedure, settings),
        topology=topology, tracks=tracks, clouds=clouds, pairs=[p.to_dict() for p in identity.pairs],
        lesions=[lesion.to_dict() for lesion in identity.clustering.lesions], decisions=decisions,
        images={t: _image(settings, procedure, t, row, images) for t, row in rep_rows.items()},
        time_of=lambda f: stamps.get(f, f / procedure.fps))
