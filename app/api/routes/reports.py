"""Evaluation data for the reports page (depth metrics, identity threshold grid). Empty for now:
evaluation results are not yet stored per procedure; the page shows its Layer 1/2/4 tables without."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import ProcedureDep

router = APIRouter(prefix="/api", tags=["reports"])


@router.get("/procedures/{procedure_id}/reports")
def read_reports(procedure: ProcedureDep) -> dict[str, Any]:
    """Sections by name (each a table as a list of rows, or a dict); {} when no evaluation exists."""
    return {}
