"""YAML hyperparameters: every shipped entry loads, validates and builds its model; selection; errors; schedules."""

import inspect
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
import torch as th
import yaml
from extras import skip_unless
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize, is_vecenv_wrapped

from sb3_ppodice import PPODICE
from sb3_ppodice.experiments import config
from sb3_ppodice.experiments.config import ConfigError, LinearSchedule

REPO = Path(__file__).resolve().parents[2]
# Env used to build the `default` and `atari` entries (continuous, so that TD3 applies too)
STAND_IN = {"default": "Reacher-v5", "atari": "PongNoFrameskip-v4"}  # envs without an entry of their own
SLOW_ENVS = {"Humanoid-v5", "BipedalWalker-v3"}  # the largest models / 32 envs
OFF_POLICY = {"td3", "sac", "ddpg", "dqn"}
DICE_KEYS = (
    "divergence",
    "dice_lambda",
    "lambda_quantile",
    "n_disc_steps",
    "disc_lr_factor",
    "disc_lr_schedule",
    "disc_net_arch",
    "disc_activation_fn",
    "disc_ortho_coef",
    "disc_max_grad_norm",
    "disc_recycle_threshold",
    "initial_states",
)
#: Every parameter PPODICE adds to PPO's (what the paper files may differ in)
ALL_DICE_PARAMS = frozenset(inspect.signature(PPODICE.__init__).parameters) - frozenset(
    inspect.signature(PPO.__init__).parameters
)
REQUIRED_ENVS = {
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
    "Humanoid-v5",
    "InvertedPendulum-v5",
    "Swimmer-v5",
    "BipedalWalker-v3",
    "BipedalWalkerHardcore-v3",
    "LunarLanderContinuous-v3",
    "Pendulum-v1",
    "MountainCarContinuous-v0",
    "default",
}


def _entries() -> list[Any]:
    params = []
    for conf_set, algo, path in config.shipped_files():
        for env in config.read_hyperparams_file(path):
            marks = [pytest.mark.slow] if env in SLOW_ENVS else []
            params.append(pytest.param(conf_set, algo, path, env, id=f"{conf_set}-{algo}-{env}", marks=marks))
    return params


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """MuJoCo writes MUJOCO_LOG.TXT (deprecation warnings of HalfCheetah's XML) into the working directory."""
    monkeypatch.chdir(tmp_path)


def _write(tmp_path: Path, text: str, name: str = "conf.yml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_files_are_package_data() -> None:
    shipped = {(conf_set, algo) for conf_set, algo, _ in config.shipped_files()}
    assert {("default", "ppodice"), ("default", "ppo"), ("default", "td3"), ("paper", "ppo"), ("paper", "ppodice")} <= shipped
    for _, _, path in config.shipped_files():
        assert REPO / "sb3_ppodice" / "hyperparams" in path.parents  # inside the package, found by importlib.resources


@pytest.mark.slow
def test_wheel_contains_hyperparams(tmp_path: Path) -> None:
    # only what the build reads: a copy of the whole checkout would take its virtual environments and run folders with it
    source = tmp_path / "src"
    source.mkdir()
    for name in ("setup.cfg", "pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, source / name)
    shutil.copytree(REPO / "sb3_ppodice", source / "sb3_ppodice", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path / "dist"),
            str(source),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for _, algo, path in config.shipped_files():
        assert f"sb3_ppodice/{path.relative_to(REPO / 'sb3_ppodice').as_posix()}" in names, algo
    assert "sb3_ppodice/experiments/config/checks.py" in names and "sb3_ppodice/experiments/zoo.py" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "sb3-ppodice-zoo = sb3_ppodice.experiments.zoo:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


@pytest.mark.parametrize(
    "conf_set, algo", [("default", "ppodice"), ("default", "ppo"), ("paper", "ppo"), ("paper", "ppodice")]
)
def test_ppo_family_files_cover_the_issue_envs(conf_set: str, algo: str) -> None:
    entries = config.read_hyperparams_file(config.hyperparams_path(algo, conf_set))
    assert REQUIRED_ENVS | {"CartPole-v1", "atari"} <= set(entries)


def test_td3_file_covers_the_continuous_envs() -> None:
    assert REQUIRED_ENVS <= set(config.read_hyperparams_file(config.hyperparams_path("td3")))


@pytest.mark.parametrize("conf_set, algo, path", [pytest.param(*f, id=f"{f[0]}-{f[1]}") for f in config.shipped_files()])
def test_every_entry_has_a_source_comment(conf_set: str, algo: str, path: Path) -> None:
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^[A-Za-z][^\s:]*:", line):
            comments = []  # the comment block just above the entry
            for previous in reversed(lines[:i]):
                if not previous.startswith("#"):
                    break
                comments.append(previous)
            assert any(c.startswith("# source:") for c in comments), f"{path}: entry {line!r} has no '# source:' comment"


@pytest.mark.parametrize("conf_set, algo, path, env", _entries())
def test_entry_loads_validates_and_constructs(conf_set: str, algo: str, path: Path, env: str) -> None:
    raw = config.read_hyperparams_file(path)[env]
    entry = config.validate_entry(algo, raw, path=path, env=env, required=config.REQUIRED_KEYS)
    assert entry == raw and entry is not raw
    resolved = config.resolve_hyperparams(algo, entry, path=path, env=env)
    for key, value in resolved.items():
        assert not (isinstance(value, str) and value.startswith("lin_")), key
    if env == "atari":
        skip_unless("atari", "ale_py", "cv2")  # validated and resolved above; construction needs the extra
    env_id = STAND_IN.get(env, env)
    assert config.select_entry(config.read_hyperparams_file(path), env_id) == env
    # Off-policy: a small replay buffer keeps this a construction test (buffer_size's type is validated above)
    overrides = {"buffer_size": 1000} if algo in OFF_POLICY else None
    model, settings = config.make_model(algo, env_id, path, overrides=overrides, seed=0, device="cpu")
    try:
        assert type(model) is config.get_algorithm_class(algo)
        assert settings.n_timesteps == int(raw["n_timesteps"]) > 0
        assert model.n_envs == raw.get("n_envs", 1)
        vec_env = model.get_env()
        assert is_vecenv_wrapped(vec_env, VecNormalize) == bool(raw.get("normalize", False))
        assert is_vecenv_wrapped(vec_env, VecFrameStack) == ("frame_stack" in raw)
        for key in DICE_KEYS if algo == "ppodice" else ():
            expected = resolved[key]
            assert getattr(model, key) == (list(expected) if isinstance(expected, list) else expected), key
        if "learning_rate" in raw:
            assert model.lr_schedule(1.0) == pytest.approx(float(str(raw["learning_rate"]).removeprefix("lin_")))
        for key, value in raw.get("policy_kwargs", {}).get("optimizer_kwargs", {}).items():
            assert model.policy.optimizer.defaults[key] == value, key  # e.g. the paper's Adam eps 1e-5
    finally:
        model.get_env().close()


def test_ppodice_entries_state_every_dice_key() -> None:
    for conf_set in config.CONF_SETS:
        for env, entry in config.read_hyperparams_file(config.hyperparams_path("ppodice", conf_set)).items():
            missing = [key for key in DICE_KEYS if key not in entry]
            assert not missing, f"{conf_set} ppodice {env}: {missing}"


def test_paper_files_share_one_ppo_recipe() -> None:
    ppo = config.read_hyperparams_file(config.hyperparams_path("ppo", "paper"))
    dice = config.read_hyperparams_file(config.hyperparams_path("ppodice", "paper"))
    assert set(ppo) == set(dice)
    for env in ppo:
        assert {k: v for k, v in dice[env].items() if k not in ALL_DICE_PARAMS} == ppo[env], env
        # the authors' value coefficient 0.5 on 0.5 * MSE is SB3's vf_coef 0.25
        assert ppo[env]["vf_coef"] == 0.25
    mujoco = ppo["Hopper-v5"]
    assert mujoco["learning_rate"] == "lin_3.0e-4" and mujoco["n_steps"] == 2048 and mujoco["batch_size"] == 64
    assert mujoco["normalize"] is True and mujoco["n_timesteps"] == 1e6
    assert dice["Hopper-v5"]["n_disc_steps"] == 5 and dice["Hopper-v5"]["disc_lr_factor"] == 10.0
    assert ppo["atari"]["n_steps"] * ppo["atari"]["n_envs"] // ppo["atari"]["batch_size"] == 4  # 4 minibatches
    # the authors' --eps default (Adam eps 1e-5) applies to every entry, Atari included
    for env in ppo:
        assert ppo[env]["policy_kwargs"]["optimizer_kwargs"] == {"eps": 1.0e-5}, env


PAPER_ENTRIES_IN_DEFAULT_PPODICE = (
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
    "Humanoid-v5",
    "InvertedPendulum-v5",
    "Swimmer-v5",
    "atari",
)


@pytest.mark.parametrize("env", PAPER_ENTRIES_IN_DEFAULT_PPODICE)
def test_default_ppodice_paper_entries_are_the_papers(env: str) -> None:
    """
    ppodice.yml's MuJoCo and Atari entries claim the authors' PPO protocol: their PPO keys are paper/ppodice.yml's,
    key for key; their PPO-DICE keys are our constructor defaults, the paper file's the paper's stated values.
    """
    default = config.read_hyperparams_file(config.hyperparams_path("ppodice"))
    paper = config.read_hyperparams_file(config.hyperparams_path("ppodice", "paper"))
    dice_keys = {key for key in default[env] if key in ALL_DICE_PARAMS}
    assert {k: v for k, v in default[env].items() if k not in ALL_DICE_PARAMS} == {
        k: v for k, v in paper[env].items() if k not in ALL_DICE_PARAMS
    }
    signature = inspect.signature(PPODICE.__init__).parameters
    for key in dice_keys:
        default_value = signature[key].default
        expected = f"torch.nn.{default_value.__name__}" if isinstance(default_value, type) else default_value
        if key == "disc_net_arch":
            expected = [64, 64]  # None in the signature means [64, 64]
        assert default[env][key] == expected, key
    assert paper[env]["n_disc_steps"] == 5 and paper[env]["disc_lr_factor"] == 10.0
    assert paper[env]["disc_activation_fn"] == "torch.nn.ReLU"
    assert paper[env]["divergence_estimator"] == "joint" == default[env]["divergence_estimator"]


@pytest.mark.parametrize(
    "path",
    [
        REPO / "sb3_ppodice" / "hyperparams" / "ppo.yml",
        REPO / "sb3_ppodice" / "hyperparams" / "ppodice.yml",
        REPO / "examples" / "zoo_train.sh",
    ],
    ids=lambda path: path.name,
)
def test_default_ppo_and_ppodice_bases_differ_and_the_paper_set_compares(path: Path) -> None:
    """The default `--algo ppo` (zoo v4) and `--algo ppodice` (paper) start from different PPO bases: said, with the fix."""
    text = path.read_text()
    assert "DIFFERENT PPO bases" in text and "like-for-like" in text, path
    for algo in ("ppo", "ppodice"):
        assert re.search(rf"sb3-ppodice-zoo train --algo {algo} --conf-set paper --env Hopper-v5", text), (path, algo)


@pytest.mark.parametrize(
    "conf_set, algo, path",
    [pytest.param(*f, id=f"{f[0]}-{f[1]}") for f in config.shipped_files() if "atari" in config.read_hyperparams_file(f[2])],
)
def test_files_with_an_atari_entry_say_which_env_ids(conf_set: str, algo: str, path: Path) -> None:
    header = path.read_text().split("\n\n", 1)[0]  # the comment block at the top of the file
    assert "NoFrameskip-v4" in header and "ALE/" in header and "AtariWrapper" in header, path


# --------------------------------------------------------------------------------------------------------------------
# Selection: exact env id, else atari, else default; never merged


SELECTION_YAML = """
default: &base
  policy: MlpPolicy
  n_timesteps: 1000
  gamma: 0.5
atari:
  policy: CnnPolicy
  n_timesteps: 2000
Pendulum-v1:
  policy: MlpPolicy
  n_timesteps: 3000
CartPole-v1:
  <<: *base
  n_steps: 64
"""


@pytest.fixture
def fake_atari_id() -> Any:
    env_id = "Sb3PpodiceFakeAtari-v0"
    gym.register(env_id, entry_point="ale_py.env:AtariEnv")  # is_atari reads the entry point only
    yield env_id
    del gym.envs.registry[env_id]


def test_selection_semantics(tmp_path: Path, fake_atari_id: str) -> None:
    path = _write(tmp_path, SELECTION_YAML)
    assert config.load_hyperparams("ppo", "Pendulum-v1", path) == {"policy": "MlpPolicy", "n_timesteps": 3000}  # no merge
    assert config.load_hyperparams("ppo", fake_atari_id, path)["n_timesteps"] == 2000
    assert config.load_hyperparams("ppo", "Acrobot-v1", path)["n_timesteps"] == 1000
    # inheritance only through the explicit anchor
    assert config.load_hyperparams("ppo", "CartPole-v1", path) == {
        "policy": "MlpPolicy",
        "n_timesteps": 1000,
        "gamma": 0.5,
        "n_steps": 64,
    }


def test_atari_entry_needs_an_atari_env(tmp_path: Path) -> None:
    path = _write(tmp_path, "atari:\n  policy: CnnPolicy\n  n_timesteps: 10\n")
    with pytest.raises(ConfigError) as error:
        config.load_hyperparams("ppo", "Acrobot-v1", path)
    assert str(path) in str(error.value) and "Acrobot-v1" in str(error.value) and "default" in str(error.value)


def test_atari_env_without_an_atari_entry_is_an_error(tmp_path: Path, fake_atari_id: str) -> None:
    """rl-zoo3 reads hyperparams_dict["atari"] for an Atari env (a KeyError), never `default`: the same here."""
    path = _write(tmp_path, "default:\n  policy: MlpPolicy\n  n_timesteps: 10\n")
    for select in (
        lambda: config.load_hyperparams("ppo", fake_atari_id, path),
        lambda: config.make_model("ppo", fake_atari_id, path),
    ):
        with pytest.raises(ConfigError, match="'atari'") as error:
            select()
        assert str(path) in str(error.value) and fake_atari_id in str(error.value) and error.value.env == fake_atari_id
    # an exact entry still wins
    path = _write(tmp_path, f"{fake_atari_id}:\n  policy: CnnPolicy\n  n_timesteps: 10\n", "exact.yml")
    assert config.load_hyperparams("ppo", fake_atari_id, path)["policy"] == "CnnPolicy"


# --------------------------------------------------------------------------------------------------------------------
# Errors name the file, the entry and the key

BASE = "Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 1000\n"
BAD_CONFIGS = {
    "string-float": ("ppodice", BASE + "  learning_rate: 3e-4\n", "learning_rate", "string"),
    "string-float-n-timesteps": ("ppo", "Pendulum-v1:\n  policy: MlpPolicy\n  n_timesteps: 1e6\n", "n_timesteps", "string"),
    "string-float-in-float-or-str": ("ppodice", BASE + "  dice_lambda: 1e-3\n", "dice_lambda", "string"),
    "string-float-nested": (
        "ppo",
        BASE + "  policy_kwargs:\n    log_std_init: 1e-1\n",
        "policy_kwargs.log_std_init",
        "string",
    ),
    "unknown-key": ("ppodice", BASE + "  n_disc_step: 5\n", "n_disc_step", "unknown key"),
    "unknown-key-td3": ("td3", BASE + "  n_epochs: 5\n", "n_epochs", "unknown key"),
    "unknown-policy-kwarg": (
        "ppo",
        BASE + "  policy_kwargs:\n    net_archh: [64]\n",
        "policy_kwargs.net_archh",
        "unknown key",
    ),
    "python-tag": (
        "ppo",
        BASE + "  policy_kwargs:\n    activation_fn: !!python/name:torch.nn.ReLU\n",
        "policy_kwargs.activation_fn",
        "Python",
    ),
    "python-tag-top": (
        "ppodice",
        BASE + "  disc_activation_fn: !!python/name:torch.nn.ReLU ''\n",
        "disc_activation_fn",
        "Python",
    ),
    "code-in-string": ("ppo", BASE + "  policy_kwargs: 'dict(net_arch=[64])'\n", "policy_kwargs", "mapping"),
    "normalize-code": ("ppo", BASE + '  normalize: "dict(norm_obs=True)"\n', "normalize", "mapping"),
    "wrong-type": ("ppo", BASE + "  n_steps: 64.5\n", "n_steps", "expected int"),
    "bool-for-int": ("ppo", BASE + "  n_epochs: true\n", "n_epochs", "expected int"),
    "bad-dotted-name": ("ppodice", BASE + "  disc_activation_fn: torch.nn.Relu\n", "disc_activation_fn", "cannot import"),
    "not-a-subclass": ("ppodice", BASE + "  disc_activation_fn: torch.optim.Adam\n", "disc_activation_fn", "not a subclass"),
    "bad-schedule": ("ppo", BASE + "  learning_rate: linear_3.0e-4\n", "learning_rate", "lin_"),
    "null-zoo-schedule": ("ppo", BASE + "  clip_range_vf: null\n", "clip_range_vf", "omit"),
    "set-by-command-line": ("ppo", BASE + "  seed: 3\n", "seed", "command line"),
    "missing-policy": ("ppo", "Pendulum-v1:\n  n_timesteps: 1000\n", "policy", "missing"),
    "unknown-normalize-key": (
        "ppo",
        BASE + "  normalize:\n    norm_obs: true\n    clip: 5.0\n",
        "normalize.clip",
        "unknown key",
    ),
    "unknown-noise": ("td3", BASE + "  noise_type: gaussian\n  noise_std: 0.1\n", "noise_type", "not one of"),
    # the zoo imports and calls these names with the YAML kwargs: only classes of the right kind
    "callback-any-callable": (
        "ppo",
        BASE + "  callback:\n    - subprocess.run:\n        args: [touch, /tmp/sb3_ppodice_pwned]\n",
        "callback",
        "stable_baselines3.common.callbacks.BaseCallback",
    ),
    "callback-a-wrapper": ("ppo", BASE + "  callback: gymnasium.wrappers.TimeLimit\n", "callback", "BaseCallback"),
    "env-wrapper-function": ("ppo", BASE + "  env_wrapper: os.system\n", "env_wrapper", "gymnasium.core.Wrapper"),
    "env-wrapper-callback": (
        "ppo",
        BASE + "  env_wrapper: [stable_baselines3.common.callbacks.CheckpointCallback]\n",
        "env_wrapper",
        "gymnasium.core.Wrapper",
    ),
    "vec-env-wrapper-gym-wrapper": (
        "ppo",
        BASE + "  vec_env_wrapper: gymnasium.wrappers.TimeLimit\n",
        "vec_env_wrapper",
        "VecEnvWrapper",
    ),
    "vec-env-wrapper-not-a-class": ("ppo", BASE + "  vec_env_wrapper: builtins.eval\n", "vec_env_wrapper", "VecEnvWrapper"),
    "callback-unknown-kwarg": (
        "ppo",
        BASE
        + "  callback:\n    - stable_baselines3.common.callbacks.CheckpointCallback: {save_frequency: 10, save_path: x}\n",
        "callback",
        "no argument 'save_frequency'",
    ),
    "callback-missing-kwarg": (
        "ppo",
        BASE + "  callback: stable_baselines3.common.callbacks.CheckpointCallback\n",
        "callback",
        "needs the argument(s) 'save_freq', 'save_path'",
    ),
    "env-wrapper-env-kwarg": (
        "ppo",
        BASE + "  env_wrapper:\n    - gymnasium.wrappers.TimeLimit: {env: CartPole-v1, max_episode_steps: 5}\n",
        "env_wrapper",
        "passed by rl-zoo3",
    ),
    "wrapper-cannot-import": ("ppo", BASE + "  env_wrapper: no_such_module.Wrapper\n", "env_wrapper", "cannot import"),
    # `self` is the constructor's instance, not a hyperparameter
    "self-key": ("ppo", BASE + "  self: 1\n", "self", "unknown key"),
    "self-key-ppodice": ("ppodice", BASE + "  self: null\n", "self", "unknown key"),
    "self-policy-kwarg": ("ppo", BASE + "  policy_kwargs:\n    self: 1\n", "policy_kwargs.self", "unknown key"),
    "self-normalize": ("ppo", BASE + "  normalize:\n    self: 1\n", "normalize.self", "unknown key"),
}


@pytest.mark.parametrize("algo, text, key, words", BAD_CONFIGS.values(), ids=BAD_CONFIGS.keys())
def test_bad_config_names_file_entry_and_key(tmp_path: Path, algo: str, text: str, key: str, words: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        config.load_hyperparams(algo, "Pendulum-v1", path)
    message = str(error.value)
    assert str(path) in message and "'Pendulum-v1'" in message and f"key {key!r}" in message, message
    assert words in message, message
    assert (error.value.path, error.value.env, error.value.key) == (str(path), "Pendulum-v1", key)


def test_wrappers_and_callbacks_of_the_right_kind_load_and_build(tmp_path: Path) -> None:
    text = BASE + (
        "  env_wrapper:\n    - gymnasium.wrappers.TimeLimit: {max_episode_steps: 7}\n"
        "  vec_env_wrapper:\n    - stable_baselines3.common.vec_env.VecFrameStack: {n_stack: 2}\n"
        "  callback:\n    - stable_baselines3.common.callbacks.CheckpointCallback: {save_freq: 10, save_path: ckpt}\n"
        "    - stable_baselines3.common.callbacks.StopTrainingOnMaxEpisodes:\n        max_episodes: 3\n"
    )
    path = _write(tmp_path, text)
    raw = config.load_hyperparams("ppo", "Pendulum-v1", path)
    assert raw["callback"][1] == {"stable_baselines3.common.callbacks.StopTrainingOnMaxEpisodes": {"max_episodes": 3}}
    model, settings = config.make_model("ppo", "Pendulum-v1", path, overrides={"n_steps": 64, "batch_size": 64})
    try:
        assert model.get_env().observation_space.shape == (6,)  # 2 stacked frames of 3
        assert settings.callback == raw["callback"]  # left to the caller (the zoo instantiates them)
        assert model.get_env().envs[0].spec.max_episode_steps == 7
    finally:
        model.get_env().close()


def test_missing_entry_without_default(tmp_path: Path) -> None:
    path = _write(tmp_path, BASE)
    with pytest.raises(ConfigError, match=r"no entry for 'Hopper-v5' and no 'default'") as error:
        config.load_hyperparams("ppo", "Hopper-v5", path)
    assert str(path) in str(error.value) and error.value.env == "Hopper-v5"


def test_merged_entries_need_no_budget() -> None:
    """A harness merges an entry with its own budget: validate_entry requires nothing unless asked."""
    assert config.validate_entry("ppodice", {"n_disc_steps": 2}) == {"n_disc_steps": 2}
    with pytest.raises(ConfigError, match="'n_timesteps'"):
        config.validate_entry("ppodice", {"policy": "MlpPolicy"}, required=config.REQUIRED_KEYS)


def test_a_broken_entry_elsewhere_does_not_block(tmp_path: Path) -> None:
    path = _write(tmp_path, BASE + "Hopper-v5:\n  policy: MlpPolicy\n  n_timesteps: 1e6\n")
    assert config.load_hyperparams("ppo", "Pendulum-v1", path)["n_timesteps"] == 1000


@pytest.mark.parametrize("text", ["- a\n- b\n", "Pendulum-v1: [1, 2]\n", "Pendulum-v1: {policy: [unclosed\n"])
def test_malformed_files(tmp_path: Path, text: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(str(tmp_path))):
        config.load_hyperparams("ppo", "Pendulum-v1", _write(tmp_path, text))


# --------------------------------------------------------------------------------------------------------------------
# Resolution: dotted names, schedules


def test_dotted_names_resolve_to_classes(tmp_path: Path) -> None:
    text = BASE + (
        "  disc_activation_fn: torch.nn.Tanh\n"
        "  disc_features_extractor_class: stable_baselines3.common.torch_layers.FlattenExtractor\n"
        "  policy_kwargs:\n    activation_fn: torch.nn.ELU\n    optimizer_class: torch.optim.RMSprop\n"
        "    net_arch: {pi: [32], vf: [32]}\n"
    )
    path = _write(tmp_path, text)
    resolved = config.resolve_hyperparams("ppodice", config.load_hyperparams("ppodice", "Pendulum-v1", path))
    assert resolved["disc_activation_fn"] is th.nn.Tanh
    assert resolved["policy_kwargs"]["activation_fn"] is th.nn.ELU
    assert resolved["policy_kwargs"]["optimizer_class"] is th.optim.RMSprop
    model, _ = config.make_model("ppodice", "Pendulum-v1", path, overrides={"n_steps": 64, "batch_size": 64}, seed=0)
    assert model.disc_activation_fn is th.nn.Tanh and isinstance(model.policy.optimizer, th.optim.RMSprop)


def test_resolve_dotted_name() -> None:
    assert config.resolve_dotted_name("torch.nn.ReLU") is th.nn.ReLU
    assert config.resolve_dotted_name("sb3_ppodice.PPODICE") is PPODICE
    with pytest.raises(ImportError):
        config.resolve_dotted_name("torch.nn.NoSuchThing")


def test_linear_schedules(tmp_path: Path) -> None:
    path = _write(tmp_path, BASE + "  learning_rate: lin_3.0e-4\n  clip_range: lin_0.2\n  clip_range_vf: 0.5\n")
    raw = config.load_hyperparams("ppo", "Pendulum-v1", path)
    resolved = config.resolve_hyperparams("ppo", raw)
    assert resolved["learning_rate"] == LinearSchedule(3.0e-4) and resolved["clip_range_vf"] == 0.5
    assert resolved["learning_rate"](1.0) == pytest.approx(3.0e-4) and resolved["clip_range"](0.5) == pytest.approx(0.1)
    # rl-zoo3 parses these keys itself: handed over unchanged
    zoo = config.resolve_hyperparams("ppo", raw, for_zoo=True)
    assert zoo["learning_rate"] == "lin_3.0e-4" and zoo["clip_range"] == "lin_0.2"
    model, _ = config.make_model("ppo", "Pendulum-v1", path, overrides={"n_steps": 64, "batch_size": 64})
    assert model.lr_schedule(0.25) == pytest.approx(0.25 * 3.0e-4) and model.clip_range(0.5) == pytest.approx(0.1)


class _AlgoWithOwnSchedule:
    """Stand-in for an algorithm with a schedulable key of its own (none of PPODICE's is one today)."""

    policy_aliases: dict[str, type] = {"MlpPolicy": object}  # noqa: RUF012

    def __init__(
        self,
        policy: str,
        env: Any,
        learning_rate: float | Callable[[float], float] = 1e-3,
        disc_learning_rate: float | Callable[[float], float] = 1e-2,
    ):
        pass


def test_lin_schedules_for_our_own_schedulable_keys(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(config.ALGORITHMS, "own", f"{__name__}:_AlgoWithOwnSchedule")
    path = _write(tmp_path, BASE + "  learning_rate: lin_1.0e-3\n  disc_learning_rate: lin_5.0e-2\n")
    raw = config.load_hyperparams("own", "Pendulum-v1", path)
    zoo = config.resolve_hyperparams("own", raw, for_zoo=True)
    # the zoo converts learning_rate itself, but would pass disc_learning_rate through as a string: we convert it
    assert zoo["learning_rate"] == "lin_1.0e-3" and zoo["disc_learning_rate"] == LinearSchedule(5.0e-2)
    with pytest.raises(ConfigError, match="disc_learning_rate"):
        config.load_hyperparams("own", "Pendulum-v1", _write(tmp_path, BASE + "  disc_learning_rate: lin_x\n", "bad.yml"))


def test_allowed_keys_follow_the_signature() -> None:
    keys = config.algorithm_keys("ppodice")
    assert {"n_disc_steps", "disc_lr_factor", "divergence", "dice_lambda", "n_steps", "normalize", "n_timesteps"} <= set(keys)
    assert not {"self", "env", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model"} & set(keys)
    assert "self" not in config.algorithm_keys("td3")
    assert "buffer_size" in config.algorithm_keys("td3") and "n_disc_steps" not in config.algorithm_keys("ppo")


def test_shipped_yaml_is_plain_data() -> None:
    for _, _, path in config.shipped_files():
        text = path.read_text()
        assert "!!python" not in text and "dict(" not in text, path
        yaml.safe_load(text)


@pytest.mark.parametrize("algo", ["ppo", "ppodice", "td3"])
def test_lin_schedules_resolve_for_every_algorithm(algo):
    """PPO's signature has a forward reference that defeats get_type_hints as a whole; schedules must still resolve."""
    resolved = config.resolve_hyperparams(algo, {"learning_rate": "lin_1.0e-3"})
    assert callable(resolved["learning_rate"])
    assert resolved["learning_rate"](0.5) == pytest.approx(5e-4)


def test_image_envs_are_channels_first_for_training_and_evaluation() -> None:
    """As rl-zoo3: both envs wrapped in VecTransposeImage, so SB3 adds nothing and EvalCallback sees one type."""
    import warnings

    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.vec_env import VecTransposeImage

    skip_unless("atari", "ale_py", "cv2")
    entry = config.load_hyperparams("ppodice", "BreakoutNoFrameskip-v4")
    kwargs, settings = config.split_hyperparams(config.resolve_hyperparams("ppodice", entry))
    env = config.make_vec_env_from_hyperparams("BreakoutNoFrameskip-v4", settings, n_envs=1, seed=0)
    eval_env = config.make_vec_env_from_hyperparams("BreakoutNoFrameskip-v4", settings, n_envs=1, seed=1, eval_env=True)
    assert isinstance(env, VecTransposeImage) and isinstance(eval_env, VecTransposeImage)
    assert env.observation_space.shape == (4, 84, 84)  # 4 stacked frames, channels first
    model = PPODICE(env=env, seed=0, device="cpu", **{**kwargs, "n_steps": 16, "batch_size": 16})
    assert model.get_env() is env  # SB3 did not wrap it again
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(16, callback=EvalCallback(eval_env, eval_freq=16, n_eval_episodes=1, verbose=0))
    env.close()
    eval_env.close()


def test_images_inside_a_dict_are_channels_first_too() -> None:
    """rl-zoo3's Dict branch: one image among the keys is enough to wrap the env in VecTransposeImage."""
    from gymnasium import spaces
    from image_helpers import IMAGE, ImageEnv
    from stable_baselines3.common.vec_env import VecTransposeImage

    class DictImageEnv(gym.ObservationWrapper):
        def __init__(self) -> None:
            super().__init__(ImageEnv())
            self.observation_space = spaces.Dict({"frame": IMAGE, "state": spaces.Box(-1, 1, (3,))})

        def observation(self, observation: Any) -> dict[str, Any]:
            return {"frame": observation, "state": self.observation_space["state"].sample()}

    settings = config.split_hyperparams({"n_timesteps": 16, "policy": "MultiInputPolicy"})[1]
    for eval_env in (False, True):
        env = config.make_vec_env_from_hyperparams(DictImageEnv, settings, n_envs=1, seed=0, eval_env=eval_env)
        assert isinstance(env, VecTransposeImage)
        assert env.observation_space["frame"].shape == (3, 36, 36) and env.observation_space["state"].shape == (3,)
        env.close()


def test_saved_statistics_go_where_vecnormalize_sits_in_the_chain(tmp_path: Path) -> None:
    from stable_baselines3.common.env_util import make_vec_env

    saved = VecNormalize(make_vec_env("CartPole-v1", n_envs=1, seed=0))
    saved.obs_rms.mean[:] = [1.0, 2.0, 3.0, 4.0]
    saved.save(str(tmp_path / "vecnormalize.pkl"))
    env = VecFrameStack(VecNormalize(make_vec_env("CartPole-v1", n_envs=1, seed=0)), 2)
    out, loaded = config.load_normalization(env, tmp_path / "vecnormalize.pkl")
    assert out is env and env.venv is loaded  # replaced under the frame stack
    assert list(loaded.obs_rms.mean) == [1.0, 2.0, 3.0, 4.0]
    alone, same = config.load_normalization(VecNormalize(make_vec_env("CartPole-v1")), tmp_path / "vecnormalize.pkl")
    assert alone is same and list(same.obs_rms.mean) == [1.0, 2.0, 3.0, 4.0]
    with pytest.raises(ValueError, match="has no VecNormalize"):
        config.load_normalization(VecFrameStack(make_vec_env("CartPole-v1"), 2), tmp_path / "vecnormalize.pkl")
