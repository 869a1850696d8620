"""The reports endpoint answers per procedure (empty until evaluation results are stored)."""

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
