"""The generated blocks of docs/defaults.md, docs/results.md and docs/stepsize_study.md are exactly what their
scripts rebuild from the committed run folders and panels, and each check can fail."""

from pathlib import Path

import pytest
from experiments_helpers import load_script

REPO = Path(__file__).resolve().parents[1]
#: script -> the sweep folders it reads
SCRIPTS = {
    "defaults_report": ["defaults_cartpole", "defaults_hopper"],
    "results_report": ["mujoco_v5"],
    "stepsize_report": ["stepsize_seed"],
    "spec_keys_doc": [],
    "stepsize_ppo_report": ["stepsize_batched_small", "stepsize_ppo_small", "stepsize_small_mlp"],
}


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_committed_tables_match_a_regeneration(name: str) -> None:
    for sweep in SCRIPTS[name]:
        if not (REPO / "benchmarks" / "results" / sweep / "plan.json").is_file():
            pytest.fail(f"benchmarks/results/{sweep} is not committed")
    assert load_script(name).main(["--check"]) == 0


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_the_check_can_fail(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = load_script(name)
    doc = tmp_path / "doc.md"
    doc.write_text(f"x\n{module.BEGIN}\n| a stale table |\n{module.END}\n")
    monkeypatch.setattr(module, "DOC", doc)
    assert module.main(["--check"]) == 1


def test_every_finished_mujoco_run_is_counted() -> None:
    module = load_script("results_report")
    finished = sum(
        1
        for path in (REPO / "benchmarks" / "results" / module.SWEEP).rglob("result.json")
        if '"status": "ok"' in path.read_text()
    )
    assert f"\n{finished} of 30 planned runs finished" in module.generated_block(figures=False)


def test_every_finished_stepsize_panel_is_counted() -> None:
    module = load_script("stepsize_report")
    finished = len(list((REPO / "benchmarks" / "results" / "stepsize_seed" / "panels").glob("*/panel.json")))
    assert f"\n{finished} of 12 panels finished" in module.generated_block()
