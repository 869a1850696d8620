"""Ground truth never reaches a Layer 1 decision: decision modules import no GT reader."""

from __future__ import annotations

import ast
from pathlib import Path

import app

ROOT = Path(app.__file__).parent
DECISION_MODULES = [ROOT / "pipeline" / "registry.py", ROOT / "pipeline" / "fov.py",
                    *sorted((ROOT / "pipeline" / "topology").glob("*.py")),
                    *sorted((ROOT / "engines" / "descriptor").glob("*.py"))]
FORBIDDEN = ("app.synth", "app.pipeline.evaluate", "app.db", "app.models", "torch")


def imported(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.col_offset == 0:
            names.add(node.module)
    return names


def top_level_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_no_decision_module_imports_ground_truth_or_torch_at_module_level():
    assert len(DECISION_MODULES) >= 10
    for path in DECISION_MODULES:
        for name in top_level_imports(path):
            assert not name.startswith(FORBIDDEN), f"{path.name} imports {name}"


def test_no_decision_module_reads_truth_even_lazily():
    for path in DECISION_MODULES:
        for name in imported(path):
            assert not name.startswith(("app.synth", "app.pipeline.evaluate")), f"{path.name}: {name}"
        text = path.read_text()
        assert "load_truth" not in text and "arc_length" not in text, path.name
