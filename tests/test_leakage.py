"""Ground truth never enters a pipeline decision: outside evaluation, no module of the app imports
the synthetic generator (where truth lives) or the evaluation package."""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parent.parent / "app"
GT_MODULES = ("app.synth", "app.evaluation")
# Modules whose job is to make or score against ground truth.
ALLOWED = {
    "synth", "evaluation", "commands/synth.py", "commands/evaluate.py", "commands/evaluate_depth.py",
    "commands/demo.py",
}


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_no_decision_module_imports_ground_truth():
    checked, offenders = 0, []
    for path in APP.rglob("*.py"):
        rel = path.relative_to(APP).as_posix()
        if any(rel == a or rel.startswith(a + "/") for a in ALLOWED):
            continue
        checked += 1
        bad = {m for m in _imports(path) if m.startswith(GT_MODULES)}
        if bad:
            offenders.append((rel, sorted(bad)))
    assert checked > 60
    assert offenders == []


def test_demo_reads_only_boxes_and_video_from_the_generator():
    """The demo uses the generated video and its VOC boxes as inputs (as the paper used REAL-Colon's
    boxes); the boxes' lesion ids are stored for display and never read by a stage."""
    stages = (APP / "workers" / "stages").rglob("*.py")
    assert not any("unique_id" in p.read_text() for p in stages)


def _top_level_imports(path: Path) -> set[str]:
    names = set()
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_pipeline_is_pure_at_module_level():
    """app/pipeline: numpy and dataclasses in and out; no database, HTTP or GPU framework at import."""
    forbidden = ("torch", "viser", "sqlmodel", "sqlalchemy", "fastapi", "starlette", "httpx", "huey",
                 "app.core.db", "app.models", "app.workers", "app.api")
    files = list((APP / "pipeline").rglob("*.py"))
    assert len(files) > 30
    offenders = [(p.relative_to(APP).as_posix(), sorted(m for m in _top_level_imports(p)
                                                        if m.split(".")[0] in forbidden or m.startswith(forbidden)))
                 for p in files]
    assert [o for o in offenders if o[1]] == []


def test_the_sightings_search_reads_no_ground_truth():
    """The search sees a track's frames and boxes, Layer 1's nodes and the video, nothing else: none of
    the modules it runs imports the generator or the evaluation, or reads a prompt's label or a VOC
    file's unique_id (in REAL-Colon, the annotators' lesion id)."""
    modules = [APP / "pipeline" / "proposals" / "search.py", APP / "stages" / "proposals.py",
               APP / "engines" / "tracker" / "nanotrack_scan.py"]
    for path in modules:
        assert not {m for m in _imports(path) if m.startswith(GT_MODULES)}, path
        text = path.read_text()
        assert "unique_id" not in text and ".label" not in text, path
