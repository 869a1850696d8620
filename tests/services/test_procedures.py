"""app/services/procedures.py: artifact folders named by row id (before migration 0006) move to the uid."""

from __future__ import annotations

from sqlmodel import select

from app.core.config import get_settings
from app.core.db import session_scope
from app.models import LocalCloudRow, Procedure, Track, User
from app.services.artifacts import artifacts_of
from app.services.procedures import adopt_legacy_artifacts
from tests.utils.users import new_user


def test_legacy_artifact_folders_move_to_the_uid_without_their_frame_cache():
    settings = get_settings()
    with session_scope() as session:
        owner = session.exec(select(User).where(User.email == new_user())).one()
        procedure = Procedure(name="old", owner_id=owner.id, video_file="videos/x.mp4", sha256="1" * 64,
                              size_bytes=1, fps=25, frame_count=9, width=8, height=8)
        session.add(procedure)
        session.flush()
        track = Track(procedure_id=procedure.id, source_width=8, source_height=8, work_width=8, work_height=8,
                      engine_name="e", engine_version="1")
        session.add(track)
        session.flush()
        old = settings.artifacts_dir / str(procedure.id)
        rel = f"artifacts/{procedure.id}/local3d/track_{track.id}"
        session.add(LocalCloudRow(track_id=track.id, procedure_id=procedure.id, ply_file=f"{rel}/cloud.ply",
                                  viser_file=f"{rel}/cloud.viser", point_count=1, extent=1.0, score=1.0,
                                  feasible=True, engine_name="e", engine_version="1"))
        pid = procedure.id
    (old / "topology").mkdir(parents=True)
    (old / "topology" / "topology.json").write_text("{}")
    (old / "frames" / "w0").mkdir(parents=True)
    (old / "frames" / "w0" / "0.jpg").write_bytes(b"someone else's frame")

    with session_scope() as session:
        assert adopt_legacy_artifacts(session, settings) == 1
    with session_scope(write=False) as session:
        procedure = session.get(Procedure, pid)
        cloud = session.exec(select(LocalCloudRow).where(LocalCloudRow.procedure_id == pid)).one()
    new = artifacts_of(settings, procedure)
    assert not old.exists() and (new / "topology" / "topology.json").is_file()
    assert not (new / "frames").exists()
    assert cloud.ply_file == f"artifacts/{procedure.uid}/local3d/track_{cloud.track_id}/cloud.ply"
