"""
The harness's only coupling to the rest of the package and to SB3: algorithm registry, hyperparameter loading and
model / env construction with the zoo's semantics (:mod:`sb3_ppodice.experiments.config`), diagnostics, cost estimates.
"""

from __future__ import annotations

import copy
import functools
import importlib
import inspect
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym

from sb3_ppodice.experiments import config

__all__ = [
    "ALGORITHMS",
    "algorithm_class",
    "build_training",
    "diagnostics_callback",
    "estimate_run_seconds",
    "estimate_seconds",
    "incompatibility",
    "load_entry",
    "missing_env_dependency",
    "package_version",
    "registered_envs",
    "validate_hyperparams",
]

#: Algorithm names usable in a sweep spec without ``class`` (the zoo's names) and their classes: the loader's table.
ALGORITHMS: dict[str, str] = config.ALGORITHMS

#: Algorithm class -> the action space it needs
_ACTION_SPACES = {"TD3": "Box", "SAC": "Box", "DDPG": "Box", "DQN": "Discrete"}

# Steps per second of one run on one core of a 2-core laptop (our measurements, BENCHMARKS.md), for estimates.
# Atari: Breakout with the paper's settings (8 envs, CnnPolicy, one torch thread), PPO 145 steps/s; PPODICE's rate
# depends on its discriminator design there (_atari_ppodice_rate).
_RATES: dict[str, dict[str, float]] = {
    "PPO": {"classic": 2500.0, "box2d": 1000.0, "mujoco": 1300.0, "atari": 145.0},
    "PPODICE": {"classic": 1100.0, "box2d": 550.0, "mujoco": 650.0, "atari": 7.0},
    "A2C": {"classic": 1500.0},
    "TD3": {"classic": 150.0, "box2d": 110.0, "mujoco": 90.0},
    "SAC": {"classic": 100.0, "mujoco": 60.0},
    "DQN": {"classic": 800.0},
    "REINFORCE": {"classic": 2500.0},
}
_STARTUP_SECONDS = 4.0  # interpreter + imports + env construction, per run


def _atari_ppodice_rate(hyperparams: Mapping[str, Any]) -> float:
    """
    PPODICE's steps per second on Atari, from the wall-time ratios to PPO in BENCHMARKS.md ("PPODICE on Atari"):
    an MLP on the policy's features (``disc_input`` ``"auto"`` or ``"policy_features"``) 1.91x PPO at K = 1 and 1.98x
    at K = 5; the authors' separate Nature CNN (``"observation"``, or ``"auto"`` with a features extractor of the
    discriminator's own) 5.3x at K = 1 and 7 steps/s (about 20x) at K = 5, taken for every K > 1.
    """
    ppo, k = _RATES["PPO"]["atari"], int(hyperparams.get("n_disc_steps", 1))
    from sb3_ppodice.ppodice.settings import auto_disc_input

    design = hyperparams.get("disc_input", "auto")
    if design == "auto":
        design = auto_disc_input(
            True, hyperparams.get("disc_features_extractor_class"), hyperparams.get("disc_features_extractor_kwargs")
        )
    if design == "observation":
        return ppo / 5.3 if k == 1 else _RATES["PPODICE"]["atari"]
    return ppo / (1.91 if k == 1 else 1.98)


def package_version() -> str:
    """:return: sb3-ppodice's version (part of every run's hash)"""
    from sb3_ppodice import __version__

    return __version__


@functools.cache
def algorithm_class(class_name: str) -> type:
    """
    :param class_name: Dotted name of a ``BaseAlgorithm`` subclass
    :return: The class (:func:`sb3_ppodice.experiments.config.get_algorithm_class`, cached)
    :raises ValueError: If it is not importable or not an SB3 algorithm
    """
    return config.get_algorithm_class(class_name)


def registered_envs(env_id: str) -> set[str]:
    """
    :param env_id: An env id, possibly ``module:Env-v0`` (the module is imported first, as gymnasium does)
    :return: The registered ids
    """
    module_name, sep, name = env_id.partition(":")
    if sep:
        try:
            importlib.import_module(module_name)
        except ImportError:
            return set()
    else:
        config.is_atari(name)  # registers ale-py's Atari ids (when installed) if the id is not known yet
    return set(gym.registry)


def atari_hint(env_id: str) -> str:
    """:return: What to add to an "unknown env" message when ``env_id`` looks like an Atari id, else ``""``"""
    if "NoFrameskip" in env_id or env_id.startswith("ALE/"):
        return " (Atari ids are registered by ale-py: pip install 'sb3-ppodice[atari]')"
    return ""


#: The extra that brings what an env's module needs (gymnasium raises ``DependencyNotInstalled`` without it)
ENV_EXTRAS = {"gymnasium.envs.mujoco": "mujoco", "gymnasium.envs.box2d": "box2d", "ale_py": "atari"}


@functools.cache
def missing_env_dependency(env_id: str) -> str | None:
    """
    Whether the module behind a registered env imports here; without building the env.

    :param env_id: A registered env id, possibly ``module:Env-v0``
    :return: Why it cannot be built here, naming the extra to install (``ENV_EXTRAS``), or None
    """
    spec = gym.spec(env_id.split(":")[-1])
    if not isinstance(spec.entry_point, str):
        return None
    module = spec.entry_point.split(":")[0]
    try:
        importlib.import_module(module)
    except (ImportError, gym.error.DependencyNotInstalled) as error:
        extra = next((name for prefix, name in ENV_EXTRAS.items() if module.startswith(prefix)), None)
        install = f"pip install 'sb3-ppodice[{extra}]'" if extra else f"install what {module} imports"
        return f"{env_id} cannot be built here ({type(error).__name__}: {error}): {install}"
    return None


@functools.cache
def action_space_kind(env_id: str) -> str:
    env = gym.make(env_id)
    try:
        return type(env.action_space).__name__
    finally:
        env.close()


def incompatibility(class_name: str, env_id: str) -> str | None:
    """
    :param class_name: Dotted algorithm class
    :param env_id: Env id
    :return: Why the algorithm cannot run on the env (action space), or None
    """
    short = class_name.replace(":", ".").rsplit(".", 1)[-1]
    needed = _ACTION_SPACES.get(short)
    if needed is None or action_space_kind(env_id) == needed:
        return None
    space = "continuous (Box)" if needed == "Box" else needed
    return f"{short} needs a {space} action space, {env_id} has {action_space_kind(env_id)}"


def load_entry(algo: str, class_name: str, env_id: str, path: str | None) -> tuple[dict[str, Any], str]:
    """
    The selected entry for ``algo`` on ``env_id``, raw (zoo: exact id, else ``atari``, else ``default``; never merged).

    :param algo: Algorithm name in the spec
    :param class_name: Its class
    :param env_id: Env id
    :param path: A zoo-format file (default: the shipped file, else the built-in table)
    :return: ``(entry, source)``, source saying which file and entry were selected
    """
    file = Path(path) if path is not None else config.hyperparams_path(algo) if algo in config.ALGORITHMS else None
    if file is not None and file.is_file():
        entries = config.read_hyperparams_file(file)
        selected = config.select_entry(entries, env_id, file)
        name, package = str(file), Path(__file__).resolve().parents[1]
        if file.resolve().is_relative_to(package):  # a shipped file: the same run ids wherever sb3-ppodice is installed
            name = (Path(package.name) / file.resolve().relative_to(package)).as_posix()
        return copy.deepcopy(dict(entries[selected])), f"{name} [{selected}]"
    if path is not None:
        raise ValueError(f"hyperparams_file {path!r} is not a file")
    return {"policy": "MlpPolicy"}, f"builtin [{algo}: default]"


def validate_hyperparams(algo: str, class_name: str, hyperparams: Mapping[str, Any], env_id: str) -> dict[str, Any]:
    """
    Validate a merged entry with the zoo loader's rules; a whole-number float ``n_timesteps`` becomes an int.

    :param algo: Algorithm name
    :param class_name: Its class
    :param hyperparams: The merged entry
    :param env_id: Env id (for messages)
    :return: A normalised copy
    :raises ValueError: Naming the key
    """
    result = config.validate_entry(algorithm_class(class_name), {"policy": "MlpPolicy", **hyperparams}, env=env_id)
    if isinstance(result.get("n_timesteps"), float):  # a whole number (checked), e.g. the zoo's !!float 1e6
        result["n_timesteps"] = int(result["n_timesteps"])
    return result


def build_training(
    class_name: str, env_id: str, hyperparams: Mapping[str, Any], seed: int, monitor_dir: str | None
) -> tuple[Any, Any, Any, list[Any]]:
    """
    Build the model, its training env, an evaluation env wrapped the same way (``VecNormalize`` frozen) and the
    entry's own callbacks, with the zoo's semantics (:mod:`sb3_ppodice.experiments.config`).

    :param class_name: Dotted algorithm class
    :param env_id: Env id
    :param hyperparams: The run's entry
    :param seed: Seed of the model and the envs (the eval env uses ``seed + 10_000``)
    :param monitor_dir: Folder for the Monitor CSVs
    :return: ``(model, train_env, eval_env, callbacks)``
    """
    cls = algorithm_class(class_name)
    kwargs, settings = config.split_hyperparams(config.resolve_hyperparams(cls, hyperparams))
    env = config.make_vec_env_from_hyperparams(env_id, settings, seed=seed, monitor_dir=monitor_dir)
    eval_env = config.make_vec_env_from_hyperparams(env_id, settings, n_envs=1, seed=seed + 10_000, eval_env=True)
    noise = config.action_noise(settings, env)
    if noise is not None:
        kwargs["action_noise"] = noise
    model = cls(env=env, seed=seed, verbose=0, device="cpu", **kwargs)
    return model, env, eval_env, config.make_callbacks(settings)


def check_values(class_name: str, env_id: str, hyperparams: Mapping[str, Any]) -> None:
    """
    Let the algorithm's constructor check the entry at plan time: construct it on the env without networks
    (``_init_setup_model=False``; classes without that argument are skipped) and without training.

    :param class_name: Dotted algorithm class
    :param env_id: Env id
    :param hyperparams: The run's entry
    :raises ValueError: Naming what the algorithm refused
    """
    cls = algorithm_class(class_name)
    if "_init_setup_model" not in inspect.signature(cls).parameters:
        return
    kwargs, settings = config.split_hyperparams(config.resolve_hyperparams(cls, hyperparams))
    env = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # one env stands for the entry's n_envs: the constructor reads spaces and counts, it does not step
            env = config.make_vec_env_from_hyperparams(env_id, settings, n_envs=1, seed=0)
            env = config.SpacesOnlyVecEnv(env, settings.n_envs)
            # RuntimeError: a constructor that would step or change the envs (SpacesOnlyVecEnv refuses), named
            cls(env=env, seed=0, verbose=0, device="cpu", _init_setup_model=False, **kwargs)
    except (ValueError, AssertionError, TypeError, KeyError, ImportError, RuntimeError) as error:
        raise ValueError(f"{type(error).__name__}: {error}") from None
    finally:
        if env is not None:
            env.close()


def diagnostics_callback(folder: Path) -> tuple[Any, str]:
    """
    :param folder: The run folder
    :return: ``(the policy diagnostics callback writing diagnostics.csv there, a note)``
    """
    from sb3_ppodice.common.callbacks import PolicyDiagnosticsCallback

    return (
        PolicyDiagnosticsCallback(csv_path=str(folder / "diagnostics.csv")),
        "PolicyDiagnosticsCallback(csv_path=diagnostics.csv)",
    )


def estimate_run_seconds(run: Any) -> float:
    """:return: :func:`estimate_seconds` for a :class:`~sb3_ppodice.experiments.spec.RunSpec`"""
    return estimate_seconds(run.algo_class, run.env_id, run.n_timesteps, run.evaluation, run.hyperparams)


def estimate_seconds(
    class_name: str, env_id: str, n_timesteps: int, evaluation: Any, hyperparams: Mapping[str, Any] | None = None
) -> float:
    """
    Rough wall time of one run on one core (for the dry run's plan).

    :param class_name: Dotted algorithm class
    :param env_id: Env id
    :param n_timesteps: Training length
    :param evaluation: An ``EvalSpec``
    :param hyperparams: The run's entry (PPODICE on Atari: its discriminator design sets the rate)
    :return: Seconds
    """
    try:
        env_spec = gym.spec(env_id)
        entry_point, episode = str(env_spec.entry_point), env_spec.max_episode_steps or 1000
    except gym.error.Error:
        entry_point, episode = "", 1000
    rates = _RATES.get(class_name.replace(":", ".").rsplit(".", 1)[-1], {})
    family = next((family for family in ("mujoco", "box2d") if family in entry_point), "classic")
    if "AtariEnv" in entry_point:
        # the registry's cap is in frames (400k); an agent step is 4 frames, and 27k steps (108k frames) is the usual cap
        family, episode = "atari", min(episode, 27_000)
    rate = rates.get(family, rates.get("classic", 500.0))
    if family == "atari" and class_name.replace(":", ".").rsplit(".", 1)[-1] == "PPODICE":
        rate = _atari_ppodice_rate(hyperparams or {})
    eval_steps = (n_timesteps // max(1, evaluation.freq)) * evaluation.n_episodes * episode
    return _STARTUP_SECONDS + n_timesteps / rate + eval_steps / 4000.0
