"""Ground truth must not reach Layer 4 decisions: the identity package imports neither synth nor evaluation
code, nor torch/database/HTTP modules at module level."""

import ast
from pathlib import Path

import app.pipeline.identity as identity

FORBIDDEN = ("app.synth", "app.evaluation", "torch", "sqlmodel", "sqlalchemy", "fastapi", "app.core.db")


def test_identity_modules_import_no_ground_truth_or_frameworks():
    root = Path(identity.__file__).parent
    files = sorted(root.glob("*.py"))
    assert len(files) >= 8
    for path in files:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not name.startswith(FORBIDDEN), f"{path.name} imports {name}"
