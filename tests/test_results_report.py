"""docs/results.md's tables are exactly what benchmarks/results_report.py rebuilds from the committed run folders."""

from pathlib import Path

import pytest
from experiments_helpers import load_script

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "results_report.py"


def _script():
    return load_script("results_report")


def test_committed_tables_match_a_regeneration() -> None:
    module = _script()
    if not (REPO / "benchmarks" / "results" / module.SWEEP / "plan.json").is_file():
        pytest.fail(f"benchmarks/results/{module.SWEEP} is not committed")
    assert module.main(["--check"]) == 0


def test_the_check_can_fail(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = _script()
    doc = tmp_path / "results.md"
    doc.write_text(f"x\n{module.BEGIN}\n| a stale table |\n{module.END}\n")
    monkeypatch.setattr(module, "DOC", doc)
    assert module.main(["--check"]) == 1


def test_every_finished_run_is_counted() -> None:
    module = _script()
    finished = sum(
        1
        for path in (REPO / "benchmarks" / "results" / module.SWEEP).rglob("result.json")
        if '"status": "ok"' in path.read_text()
    )
    assert f"\n{finished} of 30 planned runs finished" in module.generated_block(figures=False)
