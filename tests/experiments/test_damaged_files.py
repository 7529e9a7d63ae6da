"""One damaged file never takes a report down: the run is reported as damaged, naming the file."""

import json
import shutil
from pathlib import Path

import pytest

from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.collect import collect
from sb3_ppodice.experiments.report import build_report

SWEEP = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "screen_cartpole"


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    """A copy of the committed sweep's plan with four of its finished runs (the others count as not started)."""
    out = tmp_path / "sweep"
    out.mkdir()
    shutil.copy(SWEEP / "plan.json", out / "plan.json")
    for run in sorted(SWEEP.glob("*/CartPole-v1/*/seed_[01]"))[:4]:
        shutil.copytree(run, out / run.relative_to(SWEEP))
    return out


def _runs(out: Path) -> dict[str, Path]:
    return {str(path.relative_to(out)): path for path in sorted(out.glob("*/CartPole-v1/*/seed_*"))}


def _damage(out: Path) -> dict[str, str]:
    """Damage three of the four runs, each in another file; return run id -> the file's name."""
    names = list(_runs(out))
    folders = _runs(out)
    (folders[names[0]] / "result.json").write_text(json.dumps({"status": "banana"}))
    npz = folders[names[1]] / "evaluations.npz"
    npz.write_bytes(npz.read_bytes()[:100])  # cut short
    shutil.rmtree(folders[names[2]] / "monitor")
    return {names[0]: "result.json", names[1]: "evaluations.npz", names[2]: "monitor"}


def test_each_damaged_run_is_named_and_the_rest_is_read(sweep: Path) -> None:
    damaged = _damage(sweep)
    runs = collect(sweep).runs.set_index("run_id")
    for run_id, file in damaged.items():
        assert runs.loc[run_id, "status"] == "damaged"
        assert file in runs.loc[run_id, "damage"] and run_id in runs.loc[run_id, "damage"]
    assert "banana" in runs.loc[next(iter(damaged)), "damage"]
    (intact,) = set(_runs(sweep)) - set(damaged)
    assert runs.loc[intact, "status"] == "ok" and runs.loc[intact, "final_eval_return"] > 0


def test_the_report_lists_them_and_strict_fails(sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    damaged = _damage(sweep)
    files = build_report(sweep, n_resamples=100)
    assert files.status["damaged"] == 3 and files.status["ok"] == 1
    text = files.markdown.read_text()
    assert "Damaged runs" in text and all(run_id in text for run_id in damaged)
    assert cli.main(["sweep", "report", str(sweep), "--n-resamples", "100"]) == 0
    assert "3 damaged run(s)" in capsys.readouterr().err
    assert cli.main(["sweep", "report", str(sweep), "--n-resamples", "100", "--strict"]) == 1


@pytest.mark.parametrize("plan", [{}, {"runs": "nope"}, {"runs": [{"algo": "ppo"}]}])
def test_a_damaged_plan_is_named(sweep: Path, plan: dict, capsys: pytest.CaptureFixture[str]) -> None:
    (sweep / "plan.json").write_text(json.dumps(plan))
    with pytest.raises(ValueError, match=r"plan.json is damaged"):
        collect(sweep)
    assert cli.main(["sweep", "report", str(sweep)]) == 2
    assert "plan.json is damaged" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["progress.csv", "diagnostics.csv"])
def test_a_garbled_log_is_named(sweep: Path, name: str) -> None:
    run_id, folder = next(iter(_runs(sweep).items()))
    assert (folder / name).is_file(), f"the committed run has no {name}"
    lines = (folder / name).read_text().splitlines()
    (folder / name).write_text("\n".join([*lines[:3], '"an unclosed quote,1,2', *lines[3:6]]) + "\n")
    runs = collect(sweep).runs.set_index("run_id")
    assert runs.loc[run_id, "status"] == "damaged" and name in runs.loc[run_id, "damage"]
