"""
Deterministic evaluation of a saved model, with the "solved" verdict the field uses.

    sb3-ppodice evaluate logs/ppodice/BipedalWalker-v3_1/BipedalWalker-v3.zip --episodes 100
    python -m sb3_ppodice.experiments.evaluate MODEL --algo ppodice --env BipedalWalker-v3 --episodes 100

SB3 zips record the policy class, not the algorithm, so the algorithm (and the env) come from the run folder when
there is one: an rl-zoo3 run (``<Env>/args.yml``) or a sweep run of this package (``config.yml`` / ``config.json``
with ``algo`` and ``env``), else from ``--algo`` / ``--env``. The env is built as the run built it, from the entry
the run folder records (the sweep's ``config.yml``, rl-zoo3's ``<Env>/config.yml``): wrappers such as Atari's,
frame stacking, channels-first images and ``VecNormalize``, whose saved ``vecnormalize.pkl`` is loaded with
``training=False, norm_reward=False``. The threshold comes from ``--threshold``, else from
``sb3_ppodice.experiments.evaluate.SOLVED_THRESHOLDS``, else from gymnasium's ``reward_threshold`` of the env
(BipedalWalker-v3: 300, over 100 consecutive episodes).
"""

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_ppodice.common.model_zip import PPODICE_MEMBERS, check_model_zip, saved_file
from sb3_ppodice.experiments.arguments import finite_float, non_negative_int, positive_int
from sb3_ppodice.experiments.config import (
    ALGORITHMS,
    ZOO_KEYS,
    get_algorithm_class,
    is_atari,
    load_normalization,
    make_vec_env_from_hyperparams,
    resolve_dotted_name,
    split_hyperparams,
)
from sb3_ppodice.experiments.integration import atari_hint, missing_env_dependency

# Thresholds that differ from (or are missing in) gymnasium's registry
SOLVED_THRESHOLDS: dict[str, float] = {
    "BipedalWalker-v3": 300.0,
    "BipedalWalkerHardcore-v3": 300.0,
    "LunarLander-v3": 200.0,
    "LunarLanderContinuous-v3": 200.0,
    "CartPole-v1": 475.0,
    "MountainCarContinuous-v0": 90.0,
    "sb3_ppodice/TwoGoal-v0": 9.0,
    "sb3_ppodice/TwoGoalDiscrete-v0": 9.0,
}


@dataclass(frozen=True)
class EvaluationResult:
    """Returns of ``n_episodes`` deterministic episodes and the verdict."""

    env_id: str
    algo: str
    n_episodes: int
    mean: float
    std: float
    min: float
    max: float
    threshold: float | None
    solved: bool | None

    def summary(self) -> str:
        """One line for a person."""
        verdict = "no threshold known" if self.solved is None else ("solved" if self.solved else "not solved")
        limit = "" if self.threshold is None else f" (threshold {self.threshold:g}: mean must exceed it)"
        return (
            f"{self.algo} on {self.env_id}: {self.mean:.2f} +- {self.std:.2f} over {self.n_episodes} episodes "
            f"(min {self.min:.2f}, max {self.max:.2f}) -> {verdict}{limit}"
        )


class _ZooArgsLoader(yaml.SafeLoader):
    """Safe loader that also reads rl-zoo3's ``args.yml`` (an OrderedDict dump) as a plain mapping."""


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
    assert isinstance(node, yaml.SequenceNode)
    pairs = loader.construct_sequence(node.value[0], deep=True) if node.value else []  # type: ignore[arg-type]
    return {str(k): v for k, v in pairs}


def _python_name(loader: yaml.SafeLoader, suffix: str, node: yaml.Node) -> str:
    """A class or function rl-zoo3 dumped by reference (an activation in ``policy_kwargs``): its dotted name"""
    return suffix


def _python_tuple(loader: yaml.SafeLoader, node: yaml.Node) -> list[Any]:
    assert isinstance(node, yaml.SequenceNode)
    return loader.construct_sequence(node, deep=True)  # type: ignore[arg-type]


_ZooArgsLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)
# rl-zoo3 dumps its config.yml with yaml.dump: an Optuna trial's or a -params entry holds Python objects. Read as
# data: a name as its dotted string, a tuple as a list; anything else still fails to parse, by name.
_ZooArgsLoader.add_multi_constructor("tag:yaml.org,2002:python/name:", _python_name)
_ZooArgsLoader.add_constructor("tag:yaml.org,2002:python/tuple", _python_tuple)


def _read_mapping(path: Path) -> dict[str, Any]:
    """
    A run folder's ``args.yml`` / ``config.yml`` / ``config.json`` as a mapping.

    :raises ValueError: When the file does not parse, naming it
    """
    try:
        with open(path) as f:
            # _ZooArgsLoader is a SafeLoader subclass: no arbitrary objects
            content = json.load(f) if path.suffix == ".json" else yaml.load(f, Loader=_ZooArgsLoader)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"the run file {str(path)!r} is damaged ({first_line}); repair or remove it") from None
    if content is None:
        return {}
    if not isinstance(content, dict):
        raise ValueError(f"the run file {str(path)!r} is damaged: a mapping was expected, got {type(content).__name__}")
    return content


def find_run_info(model_path: Path) -> dict[str, Any]:
    """
    What the run folder around ``model_path`` says: ``algo``, ``env`` and the ``vecnormalize`` path, where known.

    :param model_path: Path of the model zip
    :return: A dict with any of the keys ``algo``, ``env``, ``vecnormalize``, ``source``, ``hyperparams`` (the
        run's entry, which says how its env was built: wrappers, frame stack, normalisation), ``hyperparams_source``,
        ``env_kwargs`` (an rl-zoo3 run's ``--env-kwargs``, which replace the entry's as rl-zoo3's ``enjoy`` does),
        and ``damaged`` (what is wrong with each run file that did not parse: it matters only when ``--algo`` or
        ``--env`` is missing)
    """
    from sb3_ppodice.experiments.layout import CHECKPOINT_PREFIX  # here: the layout needs the experiments extra

    info: dict[str, Any] = {}
    damaged: list[str] = []
    folder = model_path.parent
    candidates = [folder, *[p for p in folder.iterdir() if p.is_dir()]]
    if folder.name.startswith(CHECKPOINT_PREFIX):  # a sweep run's mid-run checkpoint: the run's config is one up
        candidates.append(folder.parent)
    for candidate in candidates:
        args_file = candidate / "args.yml"
        if args_file.is_file():  # rl-zoo3 run: <run>/<Env>/args.yml, its hyperparameters in config.yml beside it
            args = _read_or_note(args_file, damaged)
            if args.get("algo") is not None:  # a damaged or foreign args.yml leaves what was found elsewhere
                info.update(algo=args.get("algo"), env=args.get("env"), source=str(args_file))
                if isinstance(args.get("env_kwargs"), dict):  # --env-kwargs: rl-zoo3's enjoy takes them over the entry's
                    info["env_kwargs"] = args["env_kwargs"]
                zoo_config = candidate / "config.yml"
                if zoo_config.is_file():
                    info["hyperparams"] = _read_or_note(zoo_config, damaged) or None  # None: damaged (noted)
                    info["hyperparams_source"] = str(zoo_config)
        for name in ("config.json", "config.yml"):
            cfg_file = candidate / name
            if "algo" not in info and cfg_file.is_file():
                cfg = _read_or_note(cfg_file, damaged)
                if "algo" in cfg:  # a sweep run of this package: its algorithm's name in the spec, and its class
                    info.update(algo=cfg["algo"], env=cfg.get("env", cfg.get("env_id")), source=str(cfg_file))
                    info["algo_class"] = cfg.get("algo_class")
                    if isinstance(cfg.get("hyperparams"), dict):
                        info.update(hyperparams=cfg["hyperparams"], hyperparams_source=str(cfg_file))
        vec_file = candidate / "vecnormalize.pkl"
        if vec_file.is_file() and "vecnormalize" not in info:  # a checkpoint's own statistics, not the run's final
            info["vecnormalize"] = vec_file
    if damaged:
        info["damaged"] = damaged
    return {k: v for k, v in info.items() if v is not None}


def _read_or_note(path: Path, damaged: list[str]) -> dict[str, Any]:
    """:func:`_read_mapping`, or ``{}`` with the reason appended to ``damaged``"""
    try:
        return _read_mapping(path)
    except ValueError as error:
        damaged.append(str(error))
        return {}


def resolve_algorithm(name: str) -> type[BaseAlgorithm]:
    """
    :param name: A short name (a key of :data:`sb3_ppodice.experiments.config.ALGORITHMS`: ``ppodice``, ``ppo``,
        ``td3``, ...) or a dotted class path
    :return: The algorithm class
    """
    if name.lower() in ALGORITHMS:
        return get_algorithm_class(name.lower())
    if "." not in name:
        raise ValueError(f"Unknown algorithm {name!r}: use one of {sorted(ALGORITHMS)} or a dotted class path")
    try:
        algo_class = resolve_dotted_name(name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ValueError(f"Cannot import algorithm {name!r}: {exc}") from exc
    if not (isinstance(algo_class, type) and issubclass(algo_class, BaseAlgorithm)):
        raise ValueError(f"{name!r} is not a stable-baselines3 algorithm class")
    return algo_class


def _same_class(given: str, run: dict[str, Any], key: str) -> bool:
    """Whether ``--algo given`` names the class of the sweep run's algorithm (``key`` is ``"algo"``)."""
    if key != "algo" or not run.get("algo_class"):
        return False
    return resolve_algorithm(given) is resolve_algorithm(str(run["algo_class"]))


def solved_threshold(env_id: str) -> float | None:
    """:return: The shipped threshold, else gymnasium's ``reward_threshold``, else None"""
    if env_id in SOLVED_THRESHOLDS:
        return SOLVED_THRESHOLDS[env_id]
    try:
        return gym.spec(env_id).reward_threshold
    except gym.error.Error:
        return None


def _evaluation_env(env_id: str, run: dict[str, Any], seed: int) -> VecEnv:
    """
    One env built as the run built its training env, from the run's entry (Atari's wrapper and frame stack, channels
    first, ``VecNormalize``); a run folder without one gets the env alone. The run's ``vecnormalize.pkl`` replaces
    the fresh statistics, frozen (``training=False, norm_reward=False``).
    """
    hyperparams = run.get("hyperparams")
    if hyperparams is None and "hyperparams_source" in run:  # the run recorded how it built its env: no guessing
        why = "; ".join(run.get("damaged", [])) or f"the run file {run['hyperparams_source']!r} is empty"
        raise ValueError(f"{why}: it says how the run built its env, which evaluate needs")
    source = run.get("hyperparams_source", env_id)
    entry = {key: value for key, value in (hyperparams or {}).items() if key in ZOO_KEYS}
    entry.setdefault("n_timesteps", 0)  # not used here; split_hyperparams wants it
    if "env_kwargs" in run:
        entry["env_kwargs"] = run["env_kwargs"]
    if entry.get("normalize") and "vecnormalize" not in run:
        raise ValueError(
            f"the run normalised its observations ('normalize' in {source!r}), but there is no vecnormalize.pkl beside "
            "the model: its statistics are needed to evaluate it"
        )
    entry["normalize"] = "vecnormalize" in run  # the statistics are the saved ones, whatever their kwargs were
    try:
        _, settings = split_hyperparams(entry)
        env = make_vec_env_from_hyperparams(env_id, settings, n_envs=1, seed=seed, eval_env=True)
        if "vecnormalize" not in run:
            return env
        env, vec_normalize = load_normalization(env, run["vecnormalize"])
    except (TypeError, ValueError, ImportError, AttributeError, AssertionError, gym.error.Error) as exc:
        # SB3 checks the saved statistics' shape against the env's with a bare assert
        raise ValueError(f"the env of {source!r} cannot be built: {exc}") from exc
    vec_normalize.training = False
    vec_normalize.norm_reward = False
    return env


def evaluate(
    model_path: str | Path,
    algo: str | None = None,
    env_id: str | None = None,
    n_episodes: int = 100,
    threshold: float | None = None,
    seed: int = 0,
    deterministic: bool = True,
) -> EvaluationResult:
    """
    Evaluate a saved model. All inputs are checked before the model is loaded.

    :param model_path: The model zip
    :param algo: Algorithm name; must agree with the run folder's when both are known
    :param env_id: Env id; must agree with the run folder's when both are known
    :param n_episodes: Number of episodes (>= 1)
    :param threshold: "Solved" when the mean return exceeds it (default: see :func:`solved_threshold`)
    :param seed: Seed of the evaluation env
    :param deterministic: Deterministic actions
    """
    from stable_baselines3.common.evaluation import evaluate_policy

    import sb3_ppodice  # noqa: F401  (registers our envs)
    from sb3_ppodice.experiments.layout import MODEL_NAME  # here: the layout needs the experiments extra

    candidate = Path(model_path)
    if candidate.is_dir() and (candidate / MODEL_NAME).is_file():  # a run folder: its final model
        candidate = candidate / MODEL_NAME
    found = saved_file(candidate)  # SB3's resolution: the path, else the path + ".zip"
    if found is None:
        raise FileNotFoundError(
            f"No model at {str(model_path)!r} (expected an SB3 .zip file, or a run folder holding {MODEL_NAME})"
        )
    path = found
    if n_episodes < 1:
        raise ValueError(f"episodes={n_episodes} must be >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed={seed!r} must be an integer >= 0 (gymnasium refuses negative seeds)")
    run = find_run_info(path)
    for key, given in (("algo", algo), ("env", env_id)):
        if given is not None and key in run and str(run[key]).lower() != given.lower() and not _same_class(given, run, key):
            raise ValueError(f"--{key} {given!r} does not match the run folder's {key} {run[key]!r} ({run['source']})")
    # a sweep's algorithm is named in its spec ("ppodice_chain", say) and built from its class
    class_name = algo or run.get("algo_class")
    algo = algo or run.get("algo")
    env_id = env_id or run.get("env")
    if (algo is None or env_id is None) and run.get("damaged"):
        raise ValueError(f"{'; '.join(run['damaged'])} (or pass --algo and --env)")
    if algo is None:
        raise ValueError(f"The algorithm of {str(path)!r} is unknown (SB3 zips do not record it): pass --algo")
    if env_id is None:
        raise ValueError(f"The env of {str(path)!r} is unknown: pass --env")
    algo_class = resolve_algorithm(class_name or algo)
    is_atari(env_id)  # registers ale-py's ids (when installed) before the lookup
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise ValueError(f"Unknown env {env_id!r}: {exc}{atari_hint(env_id)}") from exc
    missing = missing_env_dependency(env_id)
    if missing:
        raise ValueError(missing)
    saved = check_model_zip(path)  # a damaged member is named before anything else is built
    if saved.saved_by_ppodice and not issubclass(algo_class, get_algorithm_class("ppodice")):
        raise ValueError(
            f"--algo {algo!r}: {str(path)!r} was saved by PPODICE (it holds {' and '.join(PPODICE_MEMBERS)}); "
            "evaluate it with --algo ppodice"
        )

    env = _evaluation_env(env_id, run, seed)
    try:
        model = algo_class.load(path, env=env, device="cpu")
    except ValueError as exc:
        raise ValueError(f"{path} cannot run on {env_id}: {exc}") from exc
    env.seed(seed)  # load() re-seeded the env with the training seed
    returns, _ = evaluate_policy(
        model, env, n_eval_episodes=n_episodes, deterministic=deterministic, return_episode_rewards=True
    )
    arr = np.asarray(returns, dtype=np.float64)
    limit = threshold if threshold is not None else solved_threshold(env_id)
    return EvaluationResult(
        env_id=env_id,
        algo=algo,
        n_episodes=n_episodes,
        mean=float(arr.mean()),
        std=float(arr.std()),
        min=float(arr.min()),
        max=float(arr.max()),
        threshold=limit,
        solved=None if limit is None else bool(arr.mean() > limit),
    )


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``sb3-ppodice evaluate`` (shared with ``python -m sb3_ppodice.experiments.evaluate``)."""
    parser.add_argument("model", help="path of the model .zip, or a run folder (its model.zip)")
    parser.add_argument("--algo", help=f"algorithm ({', '.join(sorted(ALGORITHMS))} or a dotted class path)")
    parser.add_argument("--env", help="env id (default: from the run folder)")
    parser.add_argument("--episodes", type=positive_int, default=100, help="number of episodes (default 100)")
    parser.add_argument("--threshold", type=finite_float, help="solved when the mean return exceeds this (finite)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seed of the evaluation env (>= 0)")
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of deterministic ones")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def run(args: argparse.Namespace) -> int:
    """Run ``evaluate`` from parsed arguments; print the result. :return: exit code"""
    try:
        result = evaluate(args.model, args.algo, args.env, args.episodes, args.threshold, args.seed, not args.stochastic)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(asdict(result)) if args.json else result.summary())
    return 0


def _description() -> str:
    """:return: The module docstring as ``--help`` text (without the reST literal markers)"""
    return (__doc__ or "").strip().replace("``", "")


def add_evaluate_command(subparsers: Any) -> None:
    """
    Register ``sb3-ppodice evaluate`` (see ``sb3_ppodice.experiments.cli.COMMANDS``).

    :param subparsers: The top-level parser's subparsers
    """
    parser = subparsers.add_parser(
        "evaluate",
        help="deterministic evaluation with the solved verdict",
        description=_description(),
        formatter_class=argparse.RawDescriptionHelpFormatter,  # keeps the example commands on their own lines
    )
    add_arguments(parser).set_defaults(handler=run)


def main(argv: list[str] | None = None) -> int:
    """``python -m sb3_ppodice.experiments.evaluate``"""
    parser = add_arguments(argparse.ArgumentParser(prog="sb3-ppodice evaluate", description=__doc__.split("\n\n")[0]))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
