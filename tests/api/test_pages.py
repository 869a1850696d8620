"""Pages render for a user (editing controls only for writers); the reports endpoint answers per procedure."""

from __future__ import annotations

from tests.utils.videos import write_video


def test_reports_are_empty_without_evaluation(client, tmp_path):
    video = write_video(tmp_path / "r.mp4", frames=6)
    pid = client.post("/api/procedures", params={"filename": "r.mp4"}, content=video.read_bytes()
                      ).json()["procedure"]["id"]
    assert client.get(f"/api/procedures/{pid}/reports").json() == {}
    assert client.get("/api/procedures/999999/reports").status_code == 404


def test_procedure_pages_render(client, tmp_path):
    video = write_video(tmp_path / "p.mp4", frames=6)
    pid = client.post("/api/procedures", params={"filename": "p.mp4"}, content=video.read_bytes()
                      ).json()["procedure"]["id"]
    for page, script in (("", "viewer.js"), ("/review", "review.js"), ("/lesions", "lesions.js"),
                         ("/reports", "reports.js")):
        response = client.get(f"/procedures/{pid}{page}")
        assert response.status_code == 200 and f"/static/js/{script}" in response.text, page
        assert 'name="csrf-token" content="' in response.text and 'content=""' not in response.text


def test_reviewer_pages_have_no_editing_controls(app, tmp_path, client):
    from fastapi.testclient import TestClient

    from tests.utils.users import login, new_user

    video = write_video(tmp_path / "v.mp4", frames=6)
    pid = client.post("/api/procedures", params={"filename": "v.mp4"}, content=video.read_bytes()
                      ).json()["procedure"]["id"]
    assert 'id="new-box"' in client.get(f"/procedures/{pid}").text
    with TestClient(app) as reviewer:
        login(reviewer, new_user("reviewer"))
        viewer = reviewer.get(f"/procedures/{pid}").text
        assert 'data-writable="false"' in viewer
        for control in ('id="new-box"', 'id="track"', 'id="voc-form"', 'id="cut-form"'):
            assert control not in viewer
        assert 'id="confirm"' not in reviewer.get(f"/procedures/{pid}/review").text
        assert 'id="upload-form"' not in reviewer.get("/").text


def test_reports_serve_a_stored_evaluation(client, tmp_path):
    import json

    from app.core.config import get_settings
    from app.core.db import session_scope
    from app.models import Procedure
    from app.services.artifacts import artifacts_of
    from tests.utils.videos import write_video

    video = write_video(tmp_path / "e.mp4", frames=7)
    pid = client.post("/api/procedures", params={"filename": "e.mp4"}, content=video.read_bytes()).json()["procedure"]["id"]
    with session_scope(write=False) as session:
        out = artifacts_of(get_settings(), session.get(Procedure, pid)) / "evaluation"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "threshold_grid.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (out / "evaluation.json").write_text(json.dumps({
        "figures": {"threshold_grid": "figures/threshold_grid.png"},
        "sections": {"identity": {"table": [{"threshold": 0.5, "merged": 3, "queue": 1, "rejected": 2,
                                             "gt_mixed_clusters": 0, "purity": 1.0, "recall": 0.6, "extra": 9}]},
                     "depth": {"methods": {"classical": {"overall": {"absrel": 0.1, "rmse_mm": 4.0, "delta125": 0.9}}}},
                     "quality": {"counts": {"blur": 1}}}}))
    reports = client.get(f"/api/procedures/{pid}/reports").json()
    assert reports["identity_threshold_grid"] == [{"threshold": 0.5, "merged": 3, "queue": 1, "rejected": 2,
                                                   "gt_mixed_clusters": 0, "purity": 1.0, "recall": 0.6}]
    assert reports["depth_metrics"] == [{"method": "classical", "absrel": 0.1, "rmse_mm": 4.0, "delta125": 0.9}]
    assert reports["quality_flag_counts"] == {"blur": 1}
    figure = client.get(reports["figures"]["threshold_grid"])
    assert figure.status_code == 200 and figure.headers["content-type"] == "image/png"
    assert client.get(f"/api/procedures/{pid}/reports/figures/missing.png").status_code == 404
