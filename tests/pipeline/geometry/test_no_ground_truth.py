"""Leakage prohibition: the local-3D decision code never reads ground truth (synth truth, GT depth)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
DECISION_CODE = [ROOT / "app" / "pipeline" / "geometry", ROOT / "app" / "engines" / "depth"]
FORBIDDEN = ("app.synth", "app.pipeline.evaluate")


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_geometry_and_depth_engines_import_no_ground_truth_reader():
    files = [f for d in DECISION_CODE for f in d.rglob("*.py")]
    assert len(files) >= 8
    for f in files:
        bad = [m for m in _imports(f) if m.startswith(FORBIDDEN)]
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_no_torch_at_module_level_in_the_pure_stage():
    for f in (ROOT / "app" / "pipeline" / "geometry").rglob("*.py"):
        top = [n for n in ast.parse(f.read_text()).body if isinstance(n, ast.Import | ast.ImportFrom)]
        mods = {a.name for n in top if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module for n in top if isinstance(n, ast.ImportFrom) and n.module}
        assert not any(m.split(".")[0] in ("torch", "viser") for m in mods), f
