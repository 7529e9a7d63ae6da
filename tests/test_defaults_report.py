"""docs/defaults.md's tables are exactly what benchmarks/defaults_report.py rebuilds from the committed run folders."""

from pathlib import Path

import pytest
from experiments_helpers import load_script

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "defaults_report.py"


def _script():
    return load_script("defaults_report")


def test_committed_tables_match_a_regeneration() -> None:
    module = _script()
    for sweep in module.SWEEPS.values():
        if not (REPO / "benchmarks" / "results" / sweep / "plan.json").is_file():
            pytest.fail(f"benchmarks/results/{sweep} is not committed")
    assert module.main(["--check"]) == 0


def test_the_check_can_fail(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = _script()
    doc = tmp_path / "defaults.md"
    doc.write_text(f"x\n{module.BEGIN}\n| a stale table |\n{module.END}\n")
    monkeypatch.setattr(module, "DOC", doc)
    assert module.main(["--check"]) == 1
