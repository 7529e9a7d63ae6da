"""A run that raises or crashes is marked failed with its error, the others complete, the exit code is non-zero;
failed runs are kept unless --retry-failed."""

import json

import pytest
from experiments_helpers import child_env, write_spec

from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.layout import RESULT_NAME
from sb3_ppodice.experiments.plan import expand, load_spec
from sb3_ppodice.experiments.runner import open_sweep


def test_failing_and_crashing_runs(tmp_path, monkeypatch, capsys):
    child_env(monkeypatch)
    algorithms = {
        "ppo": {},
        "ppodice": {},
        "failing": {"class": "experiments_helpers.FailingPPO"},  # valid values, raises in its first update
        "crasher": {"class": "experiments_helpers.CrashingPPO"},  # dies by SIGKILL
    }
    spec_path = write_spec(tmp_path, seeds=[0], n_timesteps=512, algorithms=algorithms)
    out = tmp_path / "out"
    argv = ["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--quiet", "--no-report"]
    assert cli.main(argv) == 1
    results = {run.run_id: json.loads((out / run.run_id / "result.json").read_text()) for run in expand(load_spec(spec_path))}
    status = {run_id: result["status"] for run_id, result in results.items()}
    assert sorted(status.values()) == ["failed", "failed", "ok", "ok"]
    bad = next(result for run_id, result in results.items() if run_id.startswith("failing"))
    assert bad["status"] == "failed"
    assert "ValueError" in bad["error"] and "boom in the first update" in bad["error"] and "Traceback" in bad["error_tail"]
    crashed = next(result for run_id, result in results.items() if run_id.startswith("crasher"))
    assert crashed["status"] == "failed" and "SIGKILL" in crashed["error"]
    printed = capsys.readouterr().out
    assert printed.count("FAILED") == 2

    # rerun without --retry-failed: failed runs are kept (not rerun), still non-zero
    before = {run_id: (out / run_id / "result.json").read_text() for run_id in results}
    assert cli.main(argv) == 1
    assert "2 already finished (skipped), 2 failed before (kept; rerun them with --retry-failed)" in capsys.readouterr().out
    assert before == {run_id: (out / run_id / "result.json").read_text() for run_id in results}

    # --retry-failed reruns exactly the failed ones
    assert cli.main([*argv, "--retry-failed"]) == 1
    assert "0 ok, 2 failed, 2 already finished (skipped)" in capsys.readouterr().out
    for run_id, result in results.items():
        after = (out / run_id / "result.json").read_text()
        assert (after == before[run_id]) == (result["status"] == "ok")


@pytest.mark.parametrize("command", ["--dry-run", None])
def test_a_bad_value_fails_at_plan_time_before_any_folder(tmp_path, capsys, command):
    """The algorithm's own value checks run when the plan is made: exit 2, nothing written, the value named."""
    spec_path = write_spec(tmp_path, algorithms={"ppo": {}, "ppodice": {"hyperparams": {"n_disc_steps": 0}}})
    out = tmp_path / "out"
    argv = ["sweep", "run", str(spec_path), "--out", str(out), "--workers", "1"] + ([command] if command else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "algorithms.ppodice" in err and "n_disc_steps=0 must be an integer >= 1" in err
    assert not out.exists()


def test_order_seed_runs_every_algorithm_s_first_seed_first(tmp_path):
    spec_path = write_spec(tmp_path, n_timesteps=256, evaluation={"freq": 256, "n_episodes": 1})
    out = tmp_path / "out"
    argv = ["sweep", "run", str(spec_path), "--out", str(out), "--workers", "1", "--quiet", "--no-report", "--order", "seed"]
    assert cli.main(argv) == 0
    runs = expand(load_spec(spec_path))  # plan order: ppo s0, ppo s1, ppodice s0, ppodice s1
    started = sorted(runs, key=lambda run: json.loads((out / run.run_id / "status.json").read_text())["start"])
    # seed first, then longest first (a PPODICE step costs more than a PPO step)
    assert [(run.algo, run.seed) for run in started] == [("ppodice", 0), ("ppo", 0), ("ppodice", 1), ("ppo", 1)]


def test_order_seed_ranks_seeds_by_the_spec_not_by_what_is_left(tmp_path):
    """A resumed sweep whose first configuration has seeds 0 and 1 finished still runs the other's seed 0 first.

    Ranking the seeds as they first appear among the runs left put seed 2 first here, and the other configuration's
    seed 0 last (the MuJoCo sweep's PPO HalfCheetah seed 0 waited behind every seed 2-4 run).
    """
    runs = expand(load_spec(write_spec(tmp_path, seeds=[0, 1, 2])))  # plan order: ppo s0-s2, then ppodice s0-s2
    out = tmp_path / "out"
    for run in runs[:2]:  # ppo seeds 0 and 1 finished
        (out / run.run_id).mkdir(parents=True)
        (out / run.run_id / RESULT_NAME).write_text(json.dumps({"status": "ok"}))
    with open_sweep(runs, out, retry_failed=False, plan=None, seed_first=True) as (outcome, pending):
        assert sorted(outcome.skipped) == sorted(run.run_id for run in runs[:2])
        assert [(run.algo, run.seed) for run in pending] == [("ppodice", 0), ("ppodice", 1), ("ppodice", 2), ("ppo", 2)]
    with open_sweep(runs, out, retry_failed=False, plan=None) as (_, pending):  # longest first: PPODICE before PPO
        assert [(run.algo, run.seed) for run in pending] == [("ppodice", 0), ("ppodice", 1), ("ppodice", 2), ("ppo", 2)]
