"""A tiny real sweep end to end: run (2 algorithms x 1 env x 2 seeds, PPO with a 2-point grid), report, plots,
tables; a rerun skips it all."""

import json

import pandas as pd
from experiments_helpers import write_spec
from stable_baselines3 import PPO

from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.collect import collect
from sb3_ppodice.experiments.plan import expand, load_spec

PNG = b"\x89PNG\r\n\x1a\n"


def test_tiny_sweep_end_to_end(tmp_path, capsys):
    grid = {"learning_rate": [1.0e-3], "batch_size": [128, 256]}  # batch_size divides 8 envs x 32 steps
    spec_path = write_spec(tmp_path, diagnostics=True, algorithms={"ppo": {"grid": grid}, "ppodice": {}})
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2"]) == 0
    progress = capsys.readouterr().err  # the live display (one line per finished run when not on a terminal)
    assert "[sweep] 6/6 done (0 failed), 0 running" in progress and "ETA" in progress
    runs = expand(load_spec(spec_path))
    assert len(runs) == 6
    for run in runs:
        folder = out / run.run_id
        result = json.loads((folder / "result.json").read_text())
        assert result["status"] == "ok" and result["timesteps"] >= run.n_timesteps
        for name in ("run.json", "config.yml", "command.txt", "versions.json", "status.json", "evaluations.npz", "model.zip"):
            assert (folder / name).is_file(), name
        assert "torch" in json.loads((folder / "versions.json").read_text())
        assert list((folder / "monitor").glob("*.monitor.csv"))
        assert (folder / "diagnostics.csv").stat().st_size > 0  # PolicyDiagnosticsCallback(csv_path=...)
    # report and figures exist and are not empty
    report = (out / "report.md").read_text()
    assert "6 planned runs (each counted once): 6 ok" in report and "## Significance tests" in report
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html  # self-contained
    figures = sorted((out / "figures").glob("*.png"))
    assert {path.name.split("_")[0] for path in figures} == {
        "curves",
        "heatmap",
        "boxplot",
        "intervals",
        "diagnostics",
        "ppodice",
    }
    for path in figures:
        assert path.read_bytes().startswith(PNG) and path.stat().st_size > 5000
    # tidy tables: one row per run, long-format curves
    table = pd.read_parquet(out / "tables" / "runs.parquet")
    assert len(table) == 6 and table["run_id"].is_unique and set(table["status"]) == {"ok"}
    assert table["final_eval_return"].notna().all() and table["final_train_reward"].gt(0).all()
    assert set(table["hp.batch_size"].dropna()) == {128, 256}
    curves = pd.read_parquet(out / "tables" / "curves.parquet")
    assert set(curves["source"]) == {"train", "eval"} and set(curves["run_id"]) == set(table["run_id"])
    diagnostics = pd.read_parquet(out / "tables" / "diagnostics.parquet")
    assert {"train/approx_kl", "diag/kl_mean"} <= set(diagnostics["key"])

    # rerun: everything finished, nothing is rerun
    before = {run.run_id: (out / run.run_id / "result.json").read_text() for run in runs}
    capsys.readouterr()
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--quiet", "--no-report"]) == 0
    assert "0 ok, 0 failed, 6 already finished (skipped)" in capsys.readouterr().out
    assert before == {run.run_id: (out / run.run_id / "result.json").read_text() for run in runs}
    assert len(collect(out).runs) == 6

    # a resumed sweep's dry run estimates the time left from the finished runs of the same configuration
    gone, kept = [run for run in runs if run.algo == "ppodice"]
    (out / gone.run_id / "result.json").unlink()
    wall = json.loads((out / kept.run_id / "result.json").read_text())["wall_time_s"]
    assert wall < 90  # printed in seconds
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "5 finished (skipped), 0 failed; 1 to run" in text
    assert f"left: 1 runs, about {wall:.0f} s with 2 worker(s) (1 of them from the wall times" in text


def test_zoo_env_wrapper_and_callback_keys_are_honoured(tmp_path):
    """The zoo's env_wrapper and callback keys mean in a sweep what they mean through the zoo (experiments/config/)."""
    hyperparams = {
        "env_wrapper": ["gymnasium.wrappers.TimeAwareObservation"],  # CartPole's 4 observations + the time step
        "callback": [{"stable_baselines3.common.callbacks.StopTrainingOnMaxEpisodes": {"max_episodes": 3}}],
    }
    algorithms = {"ppo": {"hyperparams": hyperparams}}
    spec_path = write_spec(
        tmp_path, seeds=[0], n_timesteps=20_000, evaluation={"freq": 256, "n_episodes": 1}, algorithms=algorithms
    )
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "1", "--quiet", "--no-report"]) == 0
    (run,) = expand(load_spec(spec_path))
    folder = out / run.run_id
    assert PPO.load(folder / "model.zip", device="cpu").observation_space.shape == (5,)  # the wrapper was applied
    result = json.loads((folder / "result.json").read_text())
    assert result["status"] == "ok" and result["timesteps"] < run.n_timesteps  # the callback stopped training
