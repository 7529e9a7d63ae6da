"""
A model trained past its total with a linear schedule (SB3's progress then ends below 0) saves, loads, predicts,
continues training and evaluates: directly, through the harness and through the zoo wrapper.
"""

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from experiments_helpers import write_spec
from extras import import_extra

from sb3_ppodice import PPODICE
from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.evaluate import main as evaluate_main
from sb3_ppodice.experiments.plan import expand, load_spec

REPO = Path(__file__).resolve().parents[2]


def zoo_linear(initial_value: float) -> Callable[[float], float]:
    """rl-zoo3's ``linear_schedule``: not clamped, negative once progress is below 0."""
    return lambda progress_remaining: progress_remaining * initial_value


def _check_loads_predicts_continues(path: Path, env_id: str, capsys: pytest.CaptureFixture[str]) -> None:
    first = PPODICE.load(path, device="cpu")
    assert first._current_progress_remaining < 0  # the situation of the bug
    loaded = PPODICE.load(path, env=_vec_env(env_id, first.n_envs), device="cpu")
    obs = loaded.get_env().reset()
    action, _ = loaded.predict(obs, deterministic=True)
    assert loaded.action_space.contains(action[0])
    before = loaded.num_timesteps
    loaded.learn(64, reset_num_timesteps=False)
    assert loaded.num_timesteps > before
    assert loaded.disc_optimizer.param_groups[0]["lr"] >= 0
    capsys.readouterr()
    assert evaluate_main([str(path), "--algo", "ppodice", "--env", env_id, "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n_episodes"] == 2 and np.isfinite(result["mean"])


def _vec_env(env_id: str, n_envs: int = 1):
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env(env_id, n_envs=n_envs, seed=0)


def test_direct_model_trained_past_its_total(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = PPODICE(
        "MlpPolicy",
        "CartPole-v1",
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        learning_rate=zoo_linear(1e-3),
        disc_lr_factor=10.0,
        seed=0,
    )
    rates: list[float] = []
    original = model.disc_trainer.set_learning_rate

    def spy(rate: float) -> None:
        rates.append(rate)
        original(rate)

    model.disc_trainer.set_learning_rate = spy  # type: ignore[method-assign]
    model.learn(100)  # 4 rollouts of 32: progress ends at 1 - 128 / 100 = -0.28
    assert model._current_progress_remaining < 0
    # c * the schedule at 1 - 32 k / 100, clamped at 0 for the last update (never gradient ascent)
    assert rates == pytest.approx([10 * 1e-3 * p for p in (0.68, 0.36, 0.04, 0.0)])
    path = tmp_path / "model.zip"
    model.save(path)
    _check_loads_predicts_continues(path, "CartPole-v1", capsys)


def test_zip_with_a_negative_saved_rate_loads(tmp_path: Path) -> None:
    """Zips written before the fix stored a negative discriminator rate: they load too."""
    model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, n_epochs=1, learning_rate=zoo_linear(1e-3), seed=0)
    model.learn(100)
    model.disc_trainer.set_learning_rate(-1.0e-5)
    model.save(tmp_path / "old.zip")
    loaded = PPODICE.load(tmp_path / "old.zip", env=_vec_env("CartPole-v1"))
    loaded.learn(32, reset_num_timesteps=False)
    assert loaded.disc_optimizer.param_groups[0]["lr"] >= 0


def test_harness_model_loads_and_evaluates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # zoo CartPole settings: lin_ schedules, 8 envs x 32 steps; 1000 is not a multiple of 256
    spec_path = write_spec(
        tmp_path, n_timesteps=1000, seeds=[0], algorithms={"ppodice": {}}, evaluation={"freq": 512, "n_episodes": 1}
    )
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "1", "--quiet", "--no-report"]) == 0
    (run,) = expand(load_spec(spec_path))
    path = out / run.run_id / "model.zip"
    _check_loads_predicts_continues(path, "CartPole-v1", capsys)
    assert evaluate_main([str(path), "--episodes", "1"]) == 0  # algorithm and env from the run folder


@pytest.mark.slow
def test_zoo_model_loads_and_enjoys(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import_extra("rl_zoo3.train", "zoo")
    from sb3_ppodice.experiments import zoo

    log_folder = tmp_path / "logs"
    command = [
        sys.executable,
        "-m",
        "sb3_ppodice.experiments.zoo",
        "train",
        "--algo",
        "ppodice",
        "--env",
        "CartPole-v1",
        "-n",
        "1000",
    ]
    command += ["-f", str(log_folder), "--seed", "0", "--eval-freq", "-1", "--verbose", "0", "--num-threads", "1"]
    environ = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=environ)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    (folder,) = (log_folder / "ppodice").glob("CartPole-v1_*")
    path = folder / "CartPole-v1.zip"
    _check_loads_predicts_continues(path, "CartPole-v1", capsys)
    argv = ["enjoy", "--algo", "ppodice", "--env", "CartPole-v1", "-f", str(log_folder), "--no-render", "-n", "200"]
    monkeypatch.chdir(tmp_path)
    assert zoo.main([*argv, "--num-threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "CartPole-v1.zip" in out and "Episode Reward" in out
