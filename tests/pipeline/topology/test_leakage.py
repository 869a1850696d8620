"""Ground truth never reaches a Layer 1 decision: decision modules import no GT reader."""

from __future__ import annotations

from pathlib import Path

import app

ROOT = Path(app.__file__).parent
DECISION_MODULES = [ROOT / "pipeline" / "registry.py", ROOT / "pipeline" / "fov.py",
                    *sorted((ROOT / "pipeline" / "topology").glob("*.py")),
                    *sorted((ROOT / "engines" / "descriptor").glob("*.py"))]


def test_no_decision_module_reads_truth_even_lazily():
    """Beyond imports (tests/test_leakage.py checks those for the whole app): no truth by name."""
    assert len(DECISION_MODULES) >= 10
    for path in DECISION_MODULES:
        text = path.read_text()
        assert "load_truth" not in text and "arc_length" not in text, path.name
