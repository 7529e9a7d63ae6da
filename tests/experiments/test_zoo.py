"""rl-zoo3 integration: ``python -m sb3_ppodice.experiments.zoo train|enjoy``, our confs for PPO/TD3, ``-optimize``, errors."""

import argparse
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
import yaml
from extras import import_extra

import_extra("rl_zoo3.train", "zoo")

from stable_baselines3 import PPO, TD3  # noqa: E402

from sb3_ppodice import PPODICE  # noqa: E402
from sb3_ppodice.experiments import config, zoo  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
QUIET = ["--verbose", "0", "--num-threads", "1"]
# A tiny run, should a check that must stop the command before training be missing
TINY = ["-n", "64", "--eval-freq", "-1", "--save-freq", "-1"]


def _run_folder(log_folder: Path, algo: str, env_id: str) -> Path:
    (folder,) = (log_folder / algo).glob(f"{env_id}_*")
    return folder


def _saved_config(folder: Path, env_id: str) -> dict[str, Any]:
    with open(folder / env_id / "config.yml") as f:
        return dict(yaml.load(f, Loader=yaml.UnsafeLoader))  # the zoo writes Python tags for classes


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Keep files the zoo or MuJoCo write into the working directory out of the repository."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="module")
def ppodice_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The zoo's training command with PPODICE, run as a user would (a subprocess)."""
    log_folder = tmp_path_factory.mktemp("logs")
    command = [
        sys.executable,
        "-m",
        "sb3_ppodice.experiments.zoo",
        "train",
        "--algo",
        "ppodice",
        "--env",
        "Pendulum-v1",
        "-n",
        "2048",
    ]
    command += ["-f", str(log_folder), "--seed", "0", "--eval-freq", "1024", "--eval-episodes", "1", *QUIET]
    environ = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=log_folder, env=environ)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return log_folder


@pytest.mark.slow
def test_train_ppodice_writes_the_zoo_run_folder(ppodice_run: Path) -> None:
    folder = _run_folder(ppodice_run, "ppodice", "Pendulum-v1")
    assert (folder / "Pendulum-v1.zip").is_file()
    assert (folder / "Pendulum-v1" / "args.yml").is_file()
    evaluations = np.load(folder / "evaluations.npz")
    assert len(evaluations["timesteps"]) >= 2 and evaluations["results"].shape[1] == 1
    saved = _saved_config(folder, "Pendulum-v1")
    expected = config.load_hyperparams("ppodice", "Pendulum-v1")
    assert saved["n_disc_steps"] == expected["n_disc_steps"] == 1 and saved["use_sde"] is True
    assert saved["disc_activation_fn"] is th.nn.ReLU  # resolved from the dotted name before the zoo saw it
    model = PPODICE.load(folder / "Pendulum-v1.zip", device="cpu")
    assert model.num_timesteps >= 2048 and model.divergence == "kl" and model.dice_lambda == "target"


@pytest.mark.slow
def test_enjoy_loads_the_trained_ppodice(ppodice_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["enjoy", "--algo", "ppodice", "--env", "Pendulum-v1", "-f", str(ppodice_run), "--no-render", "-n", "250"]
    assert zoo.main([*argv, "--num-threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "Pendulum-v1.zip" in out and "Episode Reward" in out


@pytest.mark.slow
def test_train_ppo_on_hopper_v5_uses_our_conf(tmp_path: Path) -> None:
    argv = [
        "train",
        "--algo",
        "ppo",
        "--env",
        "Hopper-v5",
        "-n",
        "512",
        "-f",
        str(tmp_path),
        "--seed",
        "1",
        "--eval-freq",
        "-1",
    ]
    assert zoo.main([*argv, *QUIET]) == 0
    folder = _run_folder(tmp_path, "ppo", "Hopper-v5")
    saved = _saved_config(folder, "Hopper-v5")
    # our v5 entry (the zoo's Hopper-v4 one), not rl-zoo3's untuned `default:` without VecNormalize
    assert saved["normalize"] is True and saved["n_steps"] == 512 and saved["policy_kwargs"]["activation_fn"] is th.nn.ReLU
    assert (folder / "Hopper-v5" / "vecnormalize.pkl").is_file()
    model = PPO.load(folder / "Hopper-v5.zip", device="cpu")
    assert model.policy_kwargs["net_arch"] == {"pi": [256, 256], "vf": [256, 256]}


@pytest.mark.slow
def test_train_td3_on_hopper_v5_with_params_override(tmp_path: Path) -> None:
    argv = ["train", "--algo", "td3", "--env", "Hopper-v5", "-n", "300", "-f", str(tmp_path), "--eval-freq", "-1"]
    argv += ["-params", "learning_starts:100", "buffer_size:10000"]
    assert zoo.main([*argv, *QUIET]) == 0
    folder = _run_folder(tmp_path, "td3", "Hopper-v5")
    saved = _saved_config(folder, "Hopper-v5")
    assert saved["learning_starts"] == 100 and saved["noise_type"] == "normal" and saved["batch_size"] == 256  # -params > YAML
    model = TD3.load(folder / "Hopper-v5.zip", device="cpu")
    assert model.policy_kwargs["net_arch"] == [400, 300] and model.learning_starts == 100


def test_conf_set_paper(tmp_path: Path) -> None:
    argv = ["train", "--algo", "ppo", "--env", "Hopper-v5", "--conf-set", "paper", "-n", "64", "-f", str(tmp_path)]
    argv += ["--eval-freq", "-1", "-params", "n_steps:64", "n_epochs:1"]
    assert zoo.main([*argv, *QUIET]) == 0
    saved = _saved_config(_run_folder(tmp_path, "ppo", "Hopper-v5"), "Hopper-v5")
    assert saved["vf_coef"] == 0.25 and saved["learning_rate"] == "lin_3.0e-4"  # the zoo parses lin_ itself
    assert saved["policy_kwargs"]["activation_fn"] is th.nn.Tanh


@pytest.mark.slow
def test_optimize_runs_one_tiny_ppodice_trial(tmp_path: Path) -> None:
    import optuna

    # One enqueued trial keeps it tiny: the real sampler runs, but suggests these values
    storage_path = str(tmp_path / "study.log")
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage_path))
    study = optuna.create_study(study_name="tiny", storage=storage, direction="maximize")
    study.enqueue_trial(
        {
            "batch_size_pow": 6,
            "n_steps_pow": 6,
            "one_minus_gamma": 0.01,
            "one_minus_gae_lambda": 0.05,
            "learning_rate": 3e-4,
            "ent_coef": 1e-8,
            "clip_range": 0.2,
            "n_epochs": 1,
            "max_grad_norm": 0.5,
            "net_arch": "tiny",
            "activation_fn": "tanh",
            "n_disc_steps": 2,
            "disc_lr_factor": 3.0,
            "divergence": "chi2",
            "lambda_mode": "fixed",
            "dice_lambda_fixed": 0.1,
        }
    )
    argv = ["train", "--algo", "ppodice", "--env", "Pendulum-v1", "-optimize", "--n-trials", "1", "--n-jobs", "1"]
    argv += ["-n", "256", "--n-evaluations", "1", "--eval-episodes", "1", "--sampler", "random", "--pruner", "none"]
    argv += ["--storage", storage_path, "--study-name", "tiny", "--no-optim-plots", "-f", str(tmp_path), *QUIET]
    assert zoo.main(argv) == 0
    trials = optuna.load_study(study_name="tiny", storage=storage).trials
    assert [t.state for t in trials] == [optuna.trial.TrialState.COMPLETE]
    assert trials[0].params["divergence"] == "chi2" and np.isfinite(trials[0].value)
    assert list((tmp_path / "ppodice").glob("report_Pendulum-v1_1-trials-256-random-none_*.csv"))
    # --trial-id reuses the converter on the stored parameters
    converted = zoo.convert_ppodice_params(trials[0].params)
    assert converted["dice_lambda"] == 0.1 and converted["n_steps"] == 64 and converted["n_disc_steps"] == 2


@pytest.mark.parametrize("lambda_mode", ["adaptive", "fixed"])
def test_sampler_and_converter_agree(lambda_mode: str) -> None:
    import optuna
    from rl_zoo3.hyperparams_opt import sample_ppo_params

    params = {
        "batch_size_pow": 5,
        "n_steps_pow": 8,
        "one_minus_gamma": 0.01,
        "one_minus_gae_lambda": 0.05,
        "learning_rate": 3e-4,
        "ent_coef": 1e-3,
        "clip_range": 0.2,
        "n_epochs": 5,
        "max_grad_norm": 0.5,
        "net_arch": "small",
        "activation_fn": "relu",
        "n_disc_steps": 10,
        "disc_lr_factor": 30.0,
        "divergence": "kl",
        "lambda_mode": lambda_mode,
    }
    if lambda_mode == "fixed":
        params["dice_lambda_fixed"] = 2.0
    sampled = zoo.sample_ppodice_params(optuna.trial.FixedTrial(params), 1, 1, {})
    assert sampled == zoo.convert_ppodice_params(params)
    ppo_only = sample_ppo_params(optuna.trial.FixedTrial(params), 1, 1, {})
    assert {k: v for k, v in sampled.items() if k not in ppo_only} == {
        "n_disc_steps": 10,
        "disc_lr_factor": 30.0,
        "divergence": "kl",
        "dice_lambda": "adaptive" if lambda_mode == "adaptive" else 2.0,
    }
    assert sampled["batch_size"] == 32 and sampled["policy_kwargs"]["activation_fn"] is th.nn.ReLU


def test_register_fills_every_table() -> None:
    import rl_zoo3
    import rl_zoo3.enjoy
    import rl_zoo3.exp_manager
    import rl_zoo3.hyperparams_opt
    import rl_zoo3.train

    zoo.register()
    for module in (rl_zoo3, rl_zoo3.train, rl_zoo3.enjoy, rl_zoo3.exp_manager):
        assert module.ALGOS["ppodice"] is PPODICE
    assert rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["ppodice"] is zoo.sample_ppodice_params
    assert rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER["ppodice"] is zoo.convert_ppodice_params


@pytest.mark.parametrize("conf_set, algo, path", [pytest.param(*f, id=f"{f[0]}-{f[1]}") for f in config.shipped_files()])
def test_a_file_means_the_same_through_the_zoo(tmp_path: Path, conf_set: str, algo: str, path: Path) -> None:
    """rl-zoo3's own reader selects the same entry; through our conf module it gets the resolved one."""
    from rl_zoo3.exp_manager import ExperimentManager

    conf = zoo.ZooConf(algo, path)
    zoo.register()
    for env in [*conf, "Reacher-v5"]:
        if env in ("default", "atari"):
            continue
        zoo_raw, _ = ExperimentManager(argparse.Namespace(), algo, env, str(tmp_path), config=str(path)).read_hyperparameters()
        assert zoo_raw == config.load_hyperparams(algo, env, path), env
        module = zoo._install_conf(conf)
        zoo_resolved, _ = ExperimentManager(
            argparse.Namespace(), algo, env, str(tmp_path), config=module
        ).read_hyperparameters()
        assert zoo_resolved == config.resolve_hyperparams(algo, zoo_raw, for_zoo=True), env


BAD = {
    "string-float": ("Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 1000\n  learning_rate: 3e-4\n", "learning_rate"),
    "unknown-key": ("Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 1000\n  n_disc_step: 3\n", "n_disc_step"),
    "python-tag": (
        "Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 1000\n  disc_activation_fn: !!python/name:torch.nn.ReLU ''\n",
        "disc_activation_fn",
    ),
    "missing-entry": ("Hopper-v5:\n  policy: MlpPolicy\n  n_timesteps: 1000\n", None),
}


@pytest.mark.parametrize("text, key", BAD.values(), ids=BAD.keys())
def test_bad_conf_fails_before_training(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, key: str | None
) -> None:
    path = tmp_path / "bad.yml"
    path.write_text(text)
    argv = ["train", "--algo", "ppodice", "--env", "Pendulum-v1", "--conf-file", str(path), "-f", str(tmp_path / "logs")]
    assert zoo.main(argv) == 2
    error = capsys.readouterr().err
    assert str(path) in error and "Pendulum-v1" in error, error
    assert key is None or f"key {key!r}" in error, error
    assert not (tmp_path / "logs").exists()  # nothing started


def test_a_callback_that_is_not_a_callback_never_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`callback: [{subprocess.run: {args: [...]}}]` would be called by rl-zoo3: refused before the zoo starts."""
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.yml"
    callback = f"  callback:\n    - subprocess.run:\n        args: [touch, {marker}]\n"
    path.write_text("Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 64\n" + callback)
    argv = ["train", "--algo", "ppo", "--env", "Pendulum-v1", "--conf-file", str(path), "-f", str(tmp_path / "logs"), *QUIET]
    assert zoo.main([*argv, *TINY]) == 2
    error = capsys.readouterr().err
    assert str(path) in error and "'Pendulum-v1'" in error and "key 'callback'" in error and "BaseCallback" in error, error
    assert not marker.exists() and not (tmp_path / "logs").exists()


ABBREVIATIONS = {
    "alg": ["--alg", "ppodice"],
    "al=": ["--al=ppodice"],
    "en": ["--en", "Pendulum-v1"],
    "conf": ["--conf", "my.yml"],
    "conf-f=": ["--conf-f=my.yml"],
    "-con": ["-con", "my.yml"],
    "conf-s": ["--conf-s", "paper"],
}


@pytest.mark.parametrize("tokens", ABBREVIATIONS.values(), ids=ABBREVIATIONS.keys())
def test_abbreviations_of_our_options_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], tokens: list[str]
) -> None:
    """rl-zoo3's parser would take `--alg ppodice` as --algo behind our back (and train PPO): refused, exit 2."""
    with pytest.raises(zoo.UsageError, match="abbreviates"):
        zoo._train_argv([*tokens, "-n", "10"])
    assert zoo.main(["train", *tokens, *TINY, "-f", str(tmp_path / "logs"), *QUIET]) == 2
    assert "abbreviates" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


def test_zoo_options_and_values_that_look_alike_still_pass() -> None:
    argv = ["--algo", "ppo", "--env", "Pendulum-v1", "--env-kwargs", "g:9.8", "--eval-freq", "-1", "-conf", "m.hyperparams"]
    expected = ["--env-kwargs", "g:9.8", "--eval-freq", "-1", "--algo", "ppo", "--env", "Pendulum-v1"]
    assert zoo._train_argv(argv) == [*expected, "--conf-file", "m.hyperparams"]


def test_algo_and_env_are_passed_only_when_given(capsys: pytest.CaptureFixture[str]) -> None:
    # neither given: the zoo's defaults (ppo, CartPole-v1) apply on both sides, nothing is added but our conf
    assert zoo._train_argv(["-n", "10"]) == ["-n", "10", "--conf-file", zoo.CONF_MODULE]
    assert "hyperparameters for ppo on CartPole-v1" in capsys.readouterr().out
    assert zoo._train_argv(["--env", "Pendulum-v1", "-n", "10"]) == [
        "-n",
        "10",
        "--env",
        "Pendulum-v1",
        "--conf-file",
        zoo.CONF_MODULE,
    ]
    assert zoo.sys.modules[zoo.CONF_MODULE].hyperparams.algo == "ppo"
    # repeated: the last one wins, as in the zoo's parser, and only that one is passed on
    assert zoo._train_argv(["--algo", "ppo", "--algo", "ppodice", "--env", "Pendulum-v1"])[:2] == ["--algo", "ppodice"]
    assert zoo.sys.modules[zoo.CONF_MODULE].hyperparams.algo == "ppodice"


def test_conf_set_and_conf_file_together_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["train", "--algo", "ppo", "--env", "Pendulum-v1", "--conf-set", "paper", "--conf-file", "x.yml"]
    assert zoo.main([*argv, *TINY, "-f", str(tmp_path / "logs"), *QUIET]) == 2
    assert "not both" in capsys.readouterr().err


def test_conf_set_paper_without_a_paper_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`--algo td3 --conf-set paper` would silently train with rl-zoo3's own (v4-less) td3 file."""
    argv = ["train", "--algo", "td3", "--env", "Hopper-v5", "--conf-set", "paper", "-f", str(tmp_path / "logs")]
    assert zoo.main([*argv, *TINY, *QUIET]) == 2
    error = capsys.readouterr().err
    assert "no shipped 'paper' hyperparameters for 'td3'" in error, error


def test_yaml_conf_for_an_algorithm_we_do_not_know(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`--algo tqc --conf-file x.yml`: a clean error (exit 2) naming the file and the algorithm, not a traceback."""
    path = tmp_path / "tqc.yml"
    path.write_text("Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 1000\n")
    argv = ["train", "--algo", "tqc", "--env", "Pendulum-v1", "--conf-file", str(path), "-f", str(tmp_path / "logs")]
    assert zoo.main([*argv, *TINY, *QUIET]) == 2
    error = capsys.readouterr().err
    assert str(path) in error and "'tqc'" in error and "Python conf" in error, error
    assert not (tmp_path / "logs").exists()


@pytest.fixture
def fake_atari_id() -> Any:
    import gymnasium as gym

    env_id = "Sb3PpodiceFakeAtariZoo-v0"
    gym.register(env_id, entry_point="ale_py.env:AtariEnv")  # rl-zoo3 and we read the entry point only
    yield env_id
    del gym.envs.registry[env_id]


def test_atari_env_without_an_atari_entry_fails_before_training(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fake_atari_id: str
) -> None:
    """rl-zoo3 raises KeyError('atari') there rather than use `default`: a clean error naming file and env."""
    path = tmp_path / "conf.yml"
    path.write_text("default:\n  policy: MlpPolicy\n  n_timesteps: 1000\n")
    argv = ["train", "--algo", "ppo", "--env", fake_atari_id, "--conf-file", str(path), "-f", str(tmp_path / "logs")]
    assert zoo.main([*argv, *QUIET]) == 2
    error = capsys.readouterr().err
    assert str(path) in error and fake_atari_id in error and "'atari'" in error, error


def test_python_conf_file_goes_to_the_zoo_unchanged() -> None:
    argv = zoo._train_argv(["--algo", "ppo", "--env", "Hopper-v5", "--conf-file", "my_package.hyperparams", "-n", "10"])
    assert argv == ["-n", "10", "--algo", "ppo", "--env", "Hopper-v5", "--conf-file", "my_package.hyperparams"]


def test_algorithms_without_a_shipped_file_use_the_zoo_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    assert zoo._train_argv(["--algo", "dqn", "--env", "CartPole-v1"]) == ["--algo", "dqn", "--env", "CartPole-v1"]
    assert "no shipped hyperparameters" in capsys.readouterr().err


def test_without_rl_zoo3_says_how_to_install(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "rl_zoo3", None)  # import rl_zoo3 raises ImportError
    assert zoo.main(["train", "--algo", "ppodice"]) == 1
    assert "pip install sb3-ppodice[zoo]" in capsys.readouterr().err


def test_usage() -> None:
    assert zoo.main([]) == 2 and zoo.main(["--help"]) == 0


@pytest.mark.parametrize("how", ["params", "yaml"])
def test_a_refused_value_leaves_no_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str], how: str) -> None:
    logs = tmp_path / "logs"
    args = ["train", "--algo", "ppodice", "--env", "CartPole-v1", "-f", str(logs), "--n-timesteps", "64"]
    if how == "params":
        args += ["-params", "n_disc_steps:0"]
    else:
        entries = yaml.safe_load(config.hyperparams_path("ppodice").read_text())
        conf = tmp_path / "bad.yml"
        conf.write_text(yaml.safe_dump({"CartPole-v1": {**entries["CartPole-v1"], "n_disc_steps": 0}}))
        args += ["--conf-file", str(conf)]
    assert zoo.main(args) == 2
    err = capsys.readouterr().err
    assert "n_disc_steps=0" in err and "Traceback" not in err
    assert not logs.exists()


def test_an_env_typo_is_refused_by_name_before_anything(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    logs = tmp_path / "logs"
    assert zoo.main(["train", "--algo", "ppodice", "--env", "CartPol-v1", "-f", str(logs), "--n-timesteps", "64"]) == 2
    captured = capsys.readouterr()
    assert "--env 'CartPol-v1' is not a registered env; did you mean 'CartPole-v1'?" in captured.err
    assert "hyperparameters for" not in captured.out and "Traceback" not in captured.err and not logs.exists()
