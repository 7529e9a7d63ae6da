"""``sb3-ppodice evaluate``: statistics, verdict, run-folder metadata, and clear errors."""

import json

import numpy as np
import pytest
import yaml
from stable_baselines3 import PPO

from sb3_ppodice import PPODICE
from sb3_ppodice.experiments.evaluate import evaluate, find_run_info, main, solved_threshold


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32, n_epochs=1, seed=0)
    model.learn(64)
    model.save(folder / "model.zip")
    return folder / "model.zip"


def test_prints_statistics_and_verdict(tiny_model, capsys):
    assert main([str(tiny_model), "--algo", "ppodice", "--env", "CartPole-v1", "--episodes", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n_episodes"] == 3 and result["threshold"] == 475.0
    assert result["min"] <= result["mean"] <= result["max"]
    assert result["solved"] is (result["mean"] > 475.0)
    assert main([str(tiny_model), "--algo", "ppodice", "--env", "CartPole-v1", "--episodes", "2", "--threshold", "1"]) == 0
    out = capsys.readouterr().out
    assert "+-" in out and "-> solved" in out and "threshold 1" in out


def test_matches_a_direct_evaluation(tiny_model):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    ours = evaluate(tiny_model, "ppodice", "CartPole-v1", n_episodes=4, seed=7)
    model = PPODICE.load(tiny_model)
    returns, _ = evaluate_policy(
        model, make_vec_env("CartPole-v1", seed=7), 4, deterministic=True, return_episode_rewards=True
    )
    assert ours.mean == pytest.approx(np.mean(returns)) and ours.std == pytest.approx(np.std(returns))


def test_algorithm_and_env_from_the_run_folder(tiny_model, capsys):
    (tiny_model.parent / "config.yml").write_text(yaml.safe_dump({"algo": "ppodice", "env": "CartPole-v1"}))
    try:
        assert find_run_info(tiny_model)["algo"] == "ppodice"
        assert main([str(tiny_model), "--episodes", "1"]) == 0
        assert "ppodice on CartPole-v1" in capsys.readouterr().out
        assert main([str(tiny_model), "--env", "Pendulum-v1", "--episodes", "1"]) == 2
        assert "does not match the run folder's env 'CartPole-v1'" in capsys.readouterr().err
        assert main([str(tiny_model.parent), "--episodes", "1"]) == 0  # the run folder itself: its model.zip
        assert "ppodice on CartPole-v1" in capsys.readouterr().out
    finally:
        (tiny_model.parent / "config.yml").unlink()


def test_a_sweep_algorithm_is_built_from_its_class(tiny_model, capsys):
    """A sweep names its algorithms in the spec (e.g. ppodice_chain); the run folder's algo_class builds them."""
    config = {"algo": "ppodice_chain", "algo_class": "sb3_ppodice.PPODICE", "env_id": "CartPole-v1"}
    (tiny_model.parent / "config.yml").write_text(yaml.safe_dump(config))
    try:
        assert main([str(tiny_model), "--episodes", "1"]) == 0
        assert "ppodice_chain on CartPole-v1" in capsys.readouterr().out
        assert main([str(tiny_model), "--algo", "ppodice", "--episodes", "1"]) == 0  # the same class: accepted
        assert main([str(tiny_model), "--algo", "ppo", "--episodes", "1"]) == 2
        assert "--algo 'ppo' does not match the run folder's algo 'ppodice_chain'" in capsys.readouterr().err
    finally:
        (tiny_model.parent / "config.yml").unlink()


def test_zoo_args_yml_is_read_safely(tmp_path):
    env_dir = tmp_path / "CartPole-v1"
    env_dir.mkdir()
    (env_dir / "args.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - algo\n    - ppodice\n  - - env\n    - CartPole-v1\n"
    )
    # rl-zoo3 writes the entry it trained with beside args.yml, in the same form
    (env_dir / "config.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - frame_stack\n    - 4\n  - - normalize\n    - true\n"
    )
    (tmp_path / "CartPole-v1.zip").write_bytes(b"")
    info = find_run_info(tmp_path / "CartPole-v1.zip")
    assert info["algo"] == "ppodice" and info["env"] == "CartPole-v1"
    assert info["hyperparams"] == {"frame_stack": 4, "normalize": True}
    assert info["hyperparams_source"] == str(env_dir / "config.yml")


def test_clear_errors(tiny_model, tmp_path, capsys):
    assert main([str(tmp_path / "nope.zip"), "--algo", "ppo", "--env", "CartPole-v1"]) == 2
    assert "No model at" in capsys.readouterr().err
    assert main([str(tmp_path), "--algo", "ppo", "--env", "CartPole-v1"]) == 2  # a folder without model.zip
    assert "or a run folder holding model.zip" in capsys.readouterr().err
    assert main([str(tiny_model), "--env", "CartPole-v1"]) == 2
    assert "pass --algo" in capsys.readouterr().err
    assert main([str(tiny_model), "--algo", "ppodice", "--env", "Pendulum-v1", "--episodes", "1"]) == 2
    assert "cannot run on Pendulum-v1" in capsys.readouterr().err
    assert main([str(tiny_model), "--algo", "nope", "--env", "CartPole-v1"]) == 2
    assert "Unknown algorithm 'nope'" in capsys.readouterr().err
    assert main([str(tiny_model), "--algo", "ppo", "--env", "NoSuchEnv-v0"]) == 2
    err = capsys.readouterr().err
    assert "Unknown env" in err and "ale-py" not in err
    assert main([str(tiny_model), "--algo", "ppo", "--env", "NoSuchGameNoFrameskip-v4"]) == 2
    assert "Unknown env 'NoSuchGameNoFrameskip-v4'" in (err := capsys.readouterr().err) and "sb3-ppodice[atari]" in err


def test_ppo_model_with_the_wrong_algorithm_is_refused(tmp_path, capsys):
    PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32).save(tmp_path / "ppo.zip")
    assert main([str(tmp_path / "ppo.zip"), "--algo", "ppodice", "--env", "CartPole-v1", "--episodes", "1"]) == 2
    assert "from_ppo" in capsys.readouterr().err


def test_thresholds():
    assert solved_threshold("BipedalWalker-v3") == 300.0
    assert solved_threshold("Hopper-v5") == 3800.0  # gymnasium's registry
    assert solved_threshold("Pendulum-v1") is None


def test_help_keeps_the_example_commands_on_their_own_lines(capsys):
    from sb3_ppodice.experiments.cli import main

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    lines = capsys.readouterr().out.splitlines()
    assert "    python -m sb3_ppodice.experiments.evaluate MODEL --algo ppodice --env BipedalWalker-v3 --episodes 100" in lines
    assert not any("``" in line for line in lines)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "high"])
def test_a_non_finite_threshold_is_refused_by_name(tmp_path, capsys, value):
    PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32).save(tmp_path / "ppo.zip")
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "ppo.zip"), "--algo", "ppo", "--env", "CartPole-v1", f"--threshold={value}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --threshold: '{value}'" in err and ("finite" in err or "not a number" in err)


def _run_folder_with_stacked_normalised_frames(folder):
    """A sweep run whose entry stacks frames above VecNormalize, saved as a sweep saves it."""
    from stable_baselines3.common.vec_env import unwrap_vec_normalize

    from sb3_ppodice.experiments.config import make_vec_env_from_hyperparams, split_hyperparams

    hyperparams = {"normalize": True, "frame_stack": 2, "n_envs": 2, "n_timesteps": 128, "policy": "MlpPolicy"}
    env = make_vec_env_from_hyperparams("CartPole-v1", split_hyperparams(hyperparams)[1], seed=0)
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0).learn(128).save(folder / "model.zip")
    unwrap_vec_normalize(env).save(str(folder / "vecnormalize.pkl"))
    config = {"algo": "ppo", "env_id": "CartPole-v1", "hyperparams": hyperparams}
    (folder / "config.yml").write_text(yaml.safe_dump(config))
    return folder / "model.zip"


def test_the_env_is_built_as_the_run_built_it(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    path = _run_folder_with_stacked_normalised_frames(tmp_path)
    ours = evaluate(path, n_episodes=3, seed=5)
    # by hand: the saved statistics, frozen, under a stack of 2 frames
    normalised = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), make_vec_env("CartPole-v1", n_envs=1, seed=5))
    normalised.training, normalised.norm_reward = False, False
    env = VecFrameStack(normalised, 2)
    model = PPO.load(path, device="cpu")
    env.seed(5)
    returns, _ = evaluate_policy(model, env, 3, deterministic=True, return_episode_rewards=True)
    assert ours.mean == pytest.approx(np.mean(returns)) and ours.std == pytest.approx(np.std(returns))


def test_a_normalised_run_without_its_statistics_is_refused(tmp_path, capsys):
    path = _run_folder_with_stacked_normalised_frames(tmp_path)
    (tmp_path / "vecnormalize.pkl").unlink()
    assert main([str(path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "no vecnormalize.pkl beside the model" in err and "config.yml" in err


def test_an_unbuildable_env_entry_is_named(tmp_path, capsys):
    path = _run_folder_with_stacked_normalised_frames(tmp_path)
    config = yaml.safe_load((tmp_path / "config.yml").read_text())
    config["hyperparams"]["env_wrapper"] = "no_such_module.Wrapper"
    (tmp_path / "config.yml").write_text(yaml.safe_dump(config))
    assert main([str(path), "--episodes", "1"]) == 2
    assert "cannot be built" in capsys.readouterr().err


def test_a_mid_run_checkpoint_is_evaluated_with_its_runs_entry_and_its_own_statistics(tmp_path):
    path = _run_folder_with_stacked_normalised_frames(tmp_path)
    whole = evaluate(path, n_episodes=2, seed=5)
    checkpoint = tmp_path / "checkpoint-128"
    checkpoint.mkdir()
    path.rename(checkpoint / "model.zip")
    (tmp_path / "vecnormalize.pkl").rename(checkpoint / "vecnormalize.pkl")
    info = find_run_info(checkpoint / "model.zip")
    assert info["algo"] == "ppo" and info["vecnormalize"] == checkpoint / "vecnormalize.pkl"
    assert evaluate(checkpoint / "model.zip", n_episodes=2, seed=5).mean == whole.mean
    # the run folder's final statistics, once there, do not replace the checkpoint's own
    (checkpoint / "vecnormalize.pkl").write_bytes((checkpoint / "vecnormalize.pkl").read_bytes())
    (tmp_path / "vecnormalize.pkl").write_bytes(b"not these")
    assert find_run_info(checkpoint / "model.zip")["vecnormalize"] == checkpoint / "vecnormalize.pkl"


def _zoo_run(folder, tiny_model, config_text):
    """rl-zoo3's layout: <run>/<Env>.zip, with args.yml and config.yml in <run>/<Env>/"""
    env_dir = folder / "CartPole-v1"
    env_dir.mkdir()
    (env_dir / "args.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - algo\n    - ppodice\n  - - env\n    - CartPole-v1\n"
    )
    (env_dir / "config.yml").write_text(config_text)
    (folder / "CartPole-v1.zip").write_bytes(tiny_model.read_bytes())
    return folder / "CartPole-v1.zip"


def test_a_zoo_config_with_python_objects_is_read_as_data(tiny_model, tmp_path):
    # what an Optuna trial's entry looks like in rl-zoo3's config.yml (yaml.dump of classes and tuples)
    text = (
        "!!python/object/apply:collections.OrderedDict\n"
        "- - - n_timesteps\n    - 64\n"
        "  - - policy_kwargs\n    - activation_fn: !!python/name:torch.nn.modules.activation.ReLU ''\n"
        "      net_arch: !!python/tuple [64, 64]\n"
    )
    path = _zoo_run(tmp_path, tiny_model, text)
    info = find_run_info(path)
    assert info["hyperparams"]["policy_kwargs"] == {
        "activation_fn": "torch.nn.modules.activation.ReLU",
        "net_arch": [64, 64],
    }
    assert evaluate(path, n_episodes=1).env_id == "CartPole-v1"


def test_a_damaged_zoo_config_is_named_not_guessed_around(tiny_model, tmp_path, capsys):
    path = _zoo_run(tmp_path, tiny_model, "frame_stack: [4\n")
    assert main([str(path), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "CartPole-v1" / "config.yml") in err and "how the run built its env" in err


def test_statistics_of_another_env_are_refused_cleanly(tmp_path, capsys):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    path = _run_folder_with_stacked_normalised_frames(tmp_path)
    VecNormalize(make_vec_env("Pendulum-v1")).save(str(tmp_path / "vecnormalize.pkl"))  # 3 observations, not 4
    assert main([str(path), "--episodes", "1"]) == 2
    assert "cannot be built" in capsys.readouterr().err


def test_a_zoo_runs_env_kwargs_replace_the_entrys_as_in_enjoy(tmp_path, monkeypatch):
    from sb3_ppodice.experiments import evaluate as module

    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32)
    model.save(tmp_path / "model.zip")
    env_dir = tmp_path / "Pendulum-v1"
    env_dir.mkdir()
    (env_dir / "args.yml").write_text(yaml.safe_dump({"algo": "ppo", "env": "Pendulum-v1", "env_kwargs": {"g": 2.0}}))
    (env_dir / "config.yml").write_text(yaml.safe_dump({"env_kwargs": {"g": 5.0}, "n_timesteps": 64}))
    seen = []
    original = module.make_vec_env_from_hyperparams

    def recording(env_id, settings, **kwargs):
        seen.append(settings.env_kwargs)
        return original(env_id, settings, **kwargs)

    monkeypatch.setattr(module, "make_vec_env_from_hyperparams", recording)
    evaluate(tmp_path / "model.zip", n_episodes=1)
    assert seen == [{"g": 2.0}]


def test_a_folder_with_statistics_and_no_config_is_evaluated_normalised(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(make_vec_env("CartPole-v1", n_envs=2, seed=0))
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0).learn(128).save(tmp_path / "model.zip")
    env.save(str(tmp_path / "vecnormalize.pkl"))
    ours = evaluate(tmp_path / "model.zip", "ppo", "CartPole-v1", n_episodes=3, seed=5)
    normalised = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), make_vec_env("CartPole-v1", n_envs=1, seed=5))
    normalised.training, normalised.norm_reward = False, False
    normalised.seed(5)
    returns, _ = evaluate_policy(PPO.load(tmp_path / "model.zip"), normalised, 3, return_episode_rewards=True)
    assert ours.mean == pytest.approx(np.mean(returns)) and ours.std == pytest.approx(np.std(returns))
