"""``sweep run --only`` and ``--out``: a bad value is refused by name (exit 2) before anything is written."""

import os
from pathlib import Path

import pytest
import yaml
from experiments_helpers import write_spec

from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.layout import check_out_dir


def test_only_keeps_the_named_algorithms(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec_path = write_spec(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--only", "ppo", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "2 runs" in text and not out.exists()
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--only", "ppo,ppodice", "--dry-run"]) == 0
    assert "4 runs" in capsys.readouterr().out


@pytest.mark.parametrize("only", ["sac", "ppo,td3", ","])
def test_only_names_an_unknown_algorithm(tmp_path: Path, only: str, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(write_spec(tmp_path)), "--out", str(out), "--only", only]) == 2
    err = capsys.readouterr().err
    assert "'--only'" in err and "allowed: ['ppo', 'ppodice']" in err and not out.exists()


def test_only_on_a_batched_spec_names_an_unknown_algorithm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from stepsize_helpers import tiny_spec

    path, _ = tiny_spec(tmp_path, algorithms=["reinforce", "ppo"])
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(path), "--out", str(out), "--only", "ppodice"]) == 2
    err = capsys.readouterr().err
    assert "'--only'" in err and "ppodice is not an algorithm of this spec; allowed: ['reinforce', 'ppo']" in err
    assert not out.exists()


def test_only_on_a_batched_spec_runs_those_panels_and_the_whole_spec_keeps_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from stepsize_helpers import tiny_spec

    from sb3_ppodice.stepsize.batched.store import panel_done

    path, spec = tiny_spec(
        tmp_path, algorithms=["reinforce", "ppo"], step_sizes={"low": 1e-3, "high": 10.0, "n": 3}, max_iterations=2
    )
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(path), "--out", str(out), "--only", "ppo", "--dry-run"]) == 0
    dry = capsys.readouterr().out
    assert "1 panels x 3 agents" in dry and "--only: the panels of reinforce are left for a later call" in dry
    assert not out.exists()
    assert cli.main(["sweep", "run", str(path), "--out", str(out), "--only", "ppo", "--no-report", "--quiet"]) == 0
    assert [panel_done(out, spec, panel) for panel in spec.panels] == [False, True]  # reinforce, ppo
    capsys.readouterr()
    assert cli.main(["sweep", "run", str(path), "--out", str(out), "--dry-run"]) == 0
    assert "finished: 1 of 2 panels" in capsys.readouterr().out


def test_an_out_under_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "a_file").write_text("x")
    out = tmp_path / "a_file" / "sweep"
    assert cli.main(["sweep", "run", str(write_spec(tmp_path)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {str(out)!r}" in err and "is a file, not a folder" in err and "Traceback" not in err


def test_an_unwritable_out_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    # root writes through a read-only mode, so the permission is denied by patching the one check that reads it
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == locked else real_access(path, mode))
    with pytest.raises(ValueError, match="is not writable"):
        check_out_dir(locked / "sweep")
    assert cli.main(["sweep", "run", str(write_spec(tmp_path)), "--out", str(locked / "sweep")]) == 2
    assert "is not writable; choose a writable --out" in capsys.readouterr().err
    assert list(locked.iterdir()) == []


def test_a_batched_spec_refuses_an_out_under_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from stepsize_helpers import tiny_spec

    path, _ = tiny_spec(tmp_path)
    (tmp_path / "a_file").write_text("x")
    assert cli.main(["sweep", "run", str(path), "--out", str(tmp_path / "a_file" / "x")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert yaml.safe_load(path.read_text())["kind"] == "stepsize_batched"


def test_only_runs_part_of_the_plan_and_the_plan_keeps_every_run(tmp_path: Path) -> None:
    import json

    spec_path = write_spec(tmp_path, seeds=[0], n_timesteps=512)
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--only", "ppo", "--workers", "1", "--quiet"]) == 0
    planned = json.loads((out / "plan.json").read_text())["runs"]
    assert sorted(run["algo"] for run in planned) == ["ppo", "ppodice"]
    finished = sorted(path.parent.relative_to(out).parts[0] for path in out.glob("*/*/*/seed_*/result.json"))
    assert finished == ["ppo"]


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["sweep", "run", "quick", "--dry-run", "--cpus-per-run", "0"], "argument --cpus-per-run: 0 must be > 0"),
        (["sweep", "run", "quick", "--dry-run", "--cpus-per-run", "nan"], "argument --cpus-per-run: 'nan' must be a finite"),
        (["sweep", "run", "quick", "--dry-run", "--max-retries", "-1"], "argument --max-retries: -1 must be >= 0"),
        (["sweep", "run", "quick", "--dry-run", "--workers", "0"], "argument --workers: 0 must be >= 1"),
        (["sweep", "report", "x", "--n-resamples", "1.5"], "argument --n-resamples: '1.5' is not an integer"),
        (["evaluate", "m.zip", "--seed", "-1"], "argument --seed: -1 must be >= 0"),
        (["evaluate", "m.zip", "--episodes", "0"], "argument --episodes: 0 must be >= 1"),
        (["evaluate", "m.zip", "--threshold", "inf"], "argument --threshold: 'inf' must be a finite number"),
    ],
)
def test_each_command_line_number_is_refused_by_name(argv: list[str], fragment: str, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    assert fragment in capsys.readouterr().err


def test_evaluate_refuses_a_negative_seed_before_loading(tmp_path: Path) -> None:
    from sb3_ppodice.experiments.evaluate import evaluate

    (tmp_path / "m.zip").write_bytes(b"not read")
    with pytest.raises(ValueError, match="seed=-1 must be an integer >= 0"):
        evaluate(tmp_path / "m.zip", "ppodice", "CartPole-v1", seed=-1)
