"""Evaluation results for the reports page: the paper's tables and figures, when the procedure has
ground truth (the demo's synthetic procedure is evaluated when it is prepared)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

from app.api.deps import ProcedureDep, SettingsDep
from app.api.schemas import Reports, binary
from app.services.artifacts import evaluation_dir

router = APIRouter(prefix="/api", tags=["reports"])


def _pick(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> list[dict[str, Any]]:
    return [{k: r.get(k) for k in keys} for r in rows]


def summarize(report: dict[str, Any], figure_url: str) -> dict[str, Any]:
    """The sections as flat tables (what the page draws), plus the figure URLs."""
    s = report["sections"]
    out: dict[str, Any] = {}
    if "rows" in s.get("revisit", {}):
        out["revisit_variants"] = _pick(s["revisit"]["rows"], ("method", "localized_fraction", "events",
                                                               "distinct_revisit_nodes", "max_gap"))
        out["localization_vs_ground_truth"] = _pick(s["revisit"]["localization"], (
            "variant", "precision", "recall", "returning_precision", "returning_recall", "repass_recall", "tolerance"))
    if "mean_iou" in s.get("tracking", {}):
        out["tracking_vs_ground_truth"] = {k: v for k, v in s["tracking"].items() if not isinstance(v, (dict, list))}
    if "table" in s.get("identity", {}):
        out["identity_threshold_grid"] = _pick(s["identity"]["table"], (
            "threshold", "merged", "queue", "rejected", "gt_mixed_clusters", "purity", "recall"))
    if "methods" in s.get("depth", {}):
        out["depth_metrics"] = [{"method": m, **{k: body["overall"].get(k) for k in ("absrel", "rmse_mm", "delta125")}}
                                for m, body in s["depth"]["methods"].items()]
    if "counts" in s.get("quality", {}):
        out["quality_flag_counts"] = s["quality"]["counts"]
    out["figures"] = {name: f"{figure_url}/{Path(path).stem}.png" for name, path in report.get("figures", {}).items()}
    return out


# exclude_unset: a section the evaluation lacks is left out, as the page expects, not sent as null.
@router.get("/procedures/{procedure_id}/reports", response_model=Reports, response_model_exclude_unset=True)
def read_reports(procedure: ProcedureDep, settings: SettingsDep) -> Reports:
    """Sections by name (tables as lists of rows, or dicts) and `figures` (PNG URLs); {} without evaluation."""
    path = evaluation_dir(settings, procedure) / "evaluation.json"
    if not path.is_file():
        return Reports()
    return Reports.model_validate(summarize(json.loads(path.read_text()),
                                            f"/api/procedures/{procedure.id}/reports/figures"))


@router.get("/procedures/{procedure_id}/reports/figures/{name}.png", response_class=FileResponse,
            responses=binary("image/png", "an evaluation figure"))
def read_report_figure(procedure: ProcedureDep, name: str, settings: SettingsDep) -> FileResponse:
    figures = evaluation_dir(settings, procedure) / "figures"
    path = figures / f"{Path(name).name}.png"
    if not path.is_file():
        raise HTTPException(status_code=404, detail=f"no figure {name!r} for this procedure")
    return FileResponse(path, media_type="image/png")
