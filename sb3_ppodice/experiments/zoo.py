"""
rl-baselines3-zoo wrapper: ``python -m sb3_ppodice.experiments.zoo train|enjoy ...`` (console script ``sb3-ppodice-zoo``).

rl-zoo3 has no plugin mechanism, so this module

1. registers ``ppodice`` in rl-zoo3's algorithm table (``rl_zoo3.utils.ALGOS``, the one dict its train, enjoy
   and experiment-manager modules share) and in its Optuna tables (``HYPERPARAMS_SAMPLER`` /
   ``HYPERPARAMS_CONVERTER``, with a PPO-DICE search space: PPO's plus K, c, the divergence and the lambda mode);
2. for ``train``, validates the entry selected for ``--env`` in our YAML file for ``--algo`` (the shipped one,
   the ``paper`` set with ``--conf-set paper``, or the user's ``--conf-file x.yml``) and hands the zoo a Python
   conf module whose ``hyperparams`` mapping loads, validates and resolves that file (the zoo would pass a dotted
   class name to SB3 as a string); a ``.py`` file or a module name given as ``--conf-file`` goes to the zoo
   unchanged. ``--algo`` / ``--env`` are passed on only where given (else the zoo's defaults, ``ppo`` and
   ``CartPole-v1``, apply on both sides), and abbreviations of the options read here (``--alg``, ``--conf``),
   which the zoo's parser would accept behind our back, are refused;
3. runs rl-zoo3's own ``train()`` / ``enjoy()`` with the rest of the command line unchanged.

rl_zoo3 is imported lazily: it is an optional extra (``pip install sb3-ppodice[zoo]``).
"""

import argparse
import shutil
import sys
import types
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_ppodice.experiments.config import (
    ALGORITHMS,
    REQUIRED_KEYS,
    ConfigError,
    hyperparams_path,
    read_hyperparams_file,
    resolve_hyperparams,
    select_entry,
    validate_entry,
)

__all__ = [
    "CONF_MODULE",
    "UsageError",
    "ZooConf",
    "convert_ppodice_params",
    "main",
    "register",
    "sample_ppodice_params",
]

#: Name under which the conf module is put in ``sys.modules`` and passed to the zoo as ``--conf-file``.
CONF_MODULE = "sb3_ppodice_zoo_conf"
INSTALL_HINT = "rl-zoo3 is not installed: pip install sb3-ppodice[zoo]"
COMMANDS = ("train", "enjoy")

# PPO-DICE search space (on top of rl-zoo3's PPO one): K, c, the divergence, the lambda mode.
DICE_SEARCH_SPACE: dict[str, list[Any]] = {
    "n_disc_steps": [1, 2, 5, 10],
    "disc_lr_factor": [1.0, 3.0, 10.0, 30.0],
    "divergence": ["kl", "chi2"],
    "lambda_mode": ["adaptive", "fixed"],
}
FIXED_LAMBDA_RANGE = (1.0e-3, 10.0)
_DICE_PARAMS = (*DICE_SEARCH_SPACE, "dice_lambda_fixed")


class ZooConf(Mapping[str, dict[str, Any]]):
    """
    The ``hyperparams`` mapping rl-zoo3 reads from a conf module: the keys of a YAML file, each entry validated
    and resolved (dotted class names into classes; the ``lin_`` strings the zoo parses itself left as they are)
    when the zoo looks it up. A fresh copy each time: the zoo mutates what it gets.

    :param algo: Algorithm name
    :param path: The zoo-format YAML file
    """

    def __init__(self, algo: str, path: str | Path):
        self.algo = algo
        self.path = Path(path)
        self._entries = read_hyperparams_file(self.path)

    def __getitem__(self, env: str) -> dict[str, Any]:
        entry = validate_entry(self.algo, self._entries[env], path=self.path, env=env, required=REQUIRED_KEYS)
        return resolve_hyperparams(self.algo, entry, for_zoo=True, path=self.path, env=env)

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def select(self, env_id: str) -> str:
        """Select (zoo semantics) and validate the entry for ``env_id``: fail here, before the zoo starts."""
        selected = select_entry(self._entries, env_id, self.path)
        self[selected]
        return selected


def convert_dice_params(sampled: Mapping[str, Any]) -> dict[str, Any]:
    """
    Turn the sampled PPO-DICE parameters into constructor keys.

    :param sampled: Optuna parameters (``n_disc_steps``, ``disc_lr_factor``, ``divergence``, ``lambda_mode`` and,
        for a fixed lambda, ``dice_lambda_fixed``)
    :return: ``n_disc_steps``, ``disc_lr_factor``, ``divergence`` and ``dice_lambda``
    """
    dice_lambda = "adaptive" if sampled["lambda_mode"] == "adaptive" else float(sampled["dice_lambda_fixed"])
    return {
        "n_disc_steps": int(sampled["n_disc_steps"]),
        "disc_lr_factor": float(sampled["disc_lr_factor"]),
        "divergence": sampled["divergence"],
        "dice_lambda": dice_lambda,
    }


def convert_ppodice_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    ``HYPERPARAMS_CONVERTER["ppodice"]``: an Optuna trial's parameters to hyperparameters (``--trial-id``).

    :param sampled_params: ``trial.params`` of a trial sampled by :func:`sample_ppodice_params`
    :return: The hyperparameters the sampler returned for that trial
    """
    from rl_zoo3.hyperparams_opt import convert_onpolicy_params

    ppo_params = {key: value for key, value in sampled_params.items() if key not in _DICE_PARAMS}
    return {**convert_onpolicy_params(ppo_params), **convert_dice_params(sampled_params)}


def sample_ppodice_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """
    ``HYPERPARAMS_SAMPLER["ppodice"]``: rl-zoo3's PPO search space plus K (``n_disc_steps``),
    c (``disc_lr_factor``), the divergence and the lambda mode (adaptive, or a fixed value on a log scale).

    :param trial: An ``optuna.Trial``
    :param n_actions: Passed to the PPO sampler
    :param n_envs: Passed to the PPO sampler
    :param additional_args: Passed to the PPO sampler
    :return: Constructor hyperparameters
    """
    from rl_zoo3.hyperparams_opt import sample_ppo_params

    hyperparams = sample_ppo_params(trial, n_actions, n_envs, additional_args)
    sampled = {name: trial.suggest_categorical(name, choices) for name, choices in DICE_SEARCH_SPACE.items()}
    if sampled["lambda_mode"] == "fixed":
        sampled["dice_lambda_fixed"] = trial.suggest_float("dice_lambda_fixed", *FIXED_LAMBDA_RANGE, log=True)
    return {**hyperparams, **convert_dice_params(sampled)}


def register() -> None:
    """Register ``ppodice`` in rl-zoo3's algorithm, sampler and converter tables (idempotent)."""
    import rl_zoo3
    import rl_zoo3.hyperparams_opt as hyperparams_opt
    import rl_zoo3.utils

    from sb3_ppodice import PPODICE

    rl_zoo3.utils.ALGOS["ppodice"] = PPODICE
    # train, enjoy and exp_manager import the same dict; cover a future copy as well
    for name in ("rl_zoo3", "rl_zoo3.train", "rl_zoo3.enjoy", "rl_zoo3.exp_manager"):
        module = sys.modules.get(name)
        algos = getattr(module, "ALGOS", None)
        if isinstance(algos, dict):
            algos["ppodice"] = PPODICE
    hyperparams_opt.HYPERPARAMS_SAMPLER["ppodice"] = sample_ppodice_params
    hyperparams_opt.HYPERPARAMS_CONVERTER["ppodice"] = convert_ppodice_params


def _install_conf(conf: ZooConf) -> str:
    """Put a conf module exposing ``hyperparams`` in ``sys.modules``; the zoo imports it by name."""
    module = types.ModuleType(CONF_MODULE, f"Hyperparameters from {conf.path} for {conf.algo} (sb3_ppodice.experiments.zoo)")
    module.hyperparams = conf  # type: ignore[attr-defined]
    module.__file__ = str(conf.path)
    sys.modules[CONF_MODULE] = module
    return CONF_MODULE


class UsageError(ValueError):
    """The ``train`` command line is ambiguous for this wrapper (e.g. an abbreviated option it reads itself)."""


# rl-zoo3's own defaults for --algo and --env (used to select our entry when the user gives neither)
ZOO_DEFAULT_ALGO = "ppo"
ZOO_DEFAULT_ENV = "CartPole-v1"
# The option strings this wrapper reads before the zoo: the zoo's parser accepts abbreviations of its own
_OUR_OPTIONS = ("--algo", "--env", "--conf-file", "-conf", "--conf-set")


def _reject_abbreviations(rest: Sequence[str]) -> None:
    """
    rl-zoo3's parser accepts unique prefixes of its options (``--alg`` for ``--algo``, ``--conf`` for
    ``--conf-file``); ours does not, so an abbreviation of an option we read would reach the zoo unseen and be
    overridden (or override our conf module). Refuse them, with argparse's prefix rule (``-con`` is ``-conf``).
    """
    for token in rest:
        if token == "--":
            break
        name = token.split("=", 1)[0]
        if not name.startswith("-") or name in ("-", "--") or name in _OUR_OPTIONS:
            continue
        matches = [option for option in _OUR_OPTIONS if option.startswith(name)]
        if matches:
            raise UsageError(
                f"{token!r} abbreviates {' or '.join(matches)}: sb3-ppodice-zoo reads {', '.join(_OUR_OPTIONS)} itself "
                "and accepts them only written in full"
            )


def _pre_parser() -> argparse.ArgumentParser:
    # Only what we need before the zoo parses the rest; None where the user did not give it.
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--algo", default=None)
    parser.add_argument("--env", default=None)
    parser.add_argument("-conf", "--conf-file", default=None)
    parser.add_argument("--conf-set", default=None, choices=("default", "paper"))
    return parser


def _check_env(env_id: str, others: Sequence[str]) -> None:
    """
    Refuse an env id that is not registered, before any hyperparameters are chosen or folders made (rl-zoo3 would
    refuse it too, but after we had printed the entry chosen for it). Skipped with ``--gym-packages``: the envs of
    those packages are registered only when the zoo imports them.

    :raises UsageError: Naming ``--env``, the id and the closest registered id
    """
    import difflib

    import gymnasium as gym

    if any(arg.startswith("--gym-packages") for arg in others):
        return
    try:
        gym.spec(env_id)
    except gym.error.Error:
        closest = difflib.get_close_matches(env_id, list(gym.registry), n=1)
        hint = f"; did you mean {closest[0]!r}?" if closest else " (see gymnasium.pprint_registry())"
        raise UsageError(f"--env {env_id!r} is not a registered env{hint}") from None


def _train_argv(rest: list[str]) -> list[str]:
    """
    Build the zoo's ``train`` command line: the user's arguments (``--algo`` and ``--env`` only where given,
    the zoo's defaults apply otherwise), with ``--conf-file`` our conf module unless the user gave a Python conf.
    """
    _reject_abbreviations(rest)
    args, others = _pre_parser().parse_known_args(rest)
    algo: str = ZOO_DEFAULT_ALGO if args.algo is None else args.algo
    env_id: str = ZOO_DEFAULT_ENV if args.env is None else args.env
    _check_env(env_id, others)
    argv = [
        *others,
        *(["--algo", algo] if args.algo is not None else []),
        *(["--env", env_id] if args.env is not None else []),
    ]
    conf_file: str | None = args.conf_file
    if conf_file is not None and args.conf_set is not None:
        raise UsageError(f"--conf-set {args.conf_set} picks one of our shipped files: give it or --conf-file, not both")
    if conf_file is not None and not conf_file.endswith((".yml", ".yaml")):
        return [*argv, "--conf-file", conf_file]  # a .py file or a module: the zoo's semantics, unchanged
    if algo not in ALGORITHMS:
        if conf_file is not None:
            raise ConfigError(
                f"sb3-ppodice-zoo validates YAML files for {', '.join(sorted(ALGORITHMS))} only, not for {algo!r}: "
                "give a Python conf (a .py file or a module) or run rl-zoo3 itself (python -m rl_zoo3.train)",
                path=conf_file,
            )
        if args.conf_set is not None:
            raise ConfigError(
                f"no shipped {args.conf_set!r} hyperparameters for {algo!r}", path=hyperparams_path(algo, args.conf_set)
            )
        print(f"sb3-ppodice-zoo: no shipped hyperparameters for {algo!r}: rl-zoo3's own are used", file=sys.stderr)
        return argv
    path = Path(conf_file) if conf_file is not None else hyperparams_path(algo, args.conf_set or "default")
    if not path.is_file():
        if conf_file is not None:
            raise ConfigError("no such file", path=path)
        if args.conf_set is not None:
            raise ConfigError(f"no shipped {args.conf_set!r} hyperparameters for {algo!r}", path=path)
        print(f"sb3-ppodice-zoo: no shipped hyperparameters for {algo!r}: rl-zoo3's own are used", file=sys.stderr)
        return argv
    conf = ZooConf(algo, path)
    selected = conf.select(env_id)
    print(f"sb3-ppodice-zoo: hyperparameters for {algo} on {env_id}: entry {selected!r} of {path}")
    return [*argv, "--conf-file", _install_conf(conf)]


def _experiment_parents(rest: Sequence[str]) -> list[Path]:
    """``[<log folder>/<algo>, <log folder>]``, as rl-zoo3's ``train`` reads them from its arguments."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("-f", "--log-folder", default="logs")
    parser.add_argument("--algo", default=ZOO_DEFAULT_ALGO)
    args, _ = parser.parse_known_args(list(rest))
    return [Path(args.log_folder) / args.algo, Path(args.log_folder)]


def _experiment_folders(rest: Sequence[str]) -> set[Path]:
    """The run folders rl-zoo3's ``train`` writes into (``<log folder>/<algo>/<env>_<n>``) that exist now."""
    root = _experiment_parents(rest)[0]
    return set(root.iterdir()) if root.is_dir() else set()


def main(argv: Sequence[str] | None = None) -> int:
    """
    ``sb3-ppodice-zoo train|enjoy [rl-zoo3 arguments]``.

    Our own option (``train`` only): ``--conf-set {default,paper}`` picks the shipped file set. ``train`` reads
    ``--algo``, ``--env``, ``--conf-file`` / ``-conf`` and ``--conf-set`` before the zoo: they must be written in
    full (rl-zoo3's abbreviations of them are refused, exit status 2). A YAML ``--conf-file`` is validated for the
    algorithms of :data:`~sb3_ppodice.experiments.config.ALGORITHMS` only; for another rl-zoo3 algorithm it is refused
    (exit status 2): give a Python conf instead.

    :param argv: Command line without the program name (default: ``sys.argv[1:]``)
    :return: Exit status
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print(
            f"usage: sb3-ppodice-zoo {{{','.join(COMMANDS)}}} [rl-zoo3 arguments] (e.g. train --algo ppodice --env Hopper-v5)"
        )
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    command, rest = argv[0], argv[1:]
    try:
        register()
        from rl_zoo3.enjoy import enjoy
        from rl_zoo3.train import train
    except ImportError as e:
        print(f"sb3-ppodice-zoo: {INSTALL_HINT} ({e})", file=sys.stderr)
        return 1
    if command == "train":
        if "-h" in rest or "--help" in rest:
            print("sb3-ppodice-zoo train: rl-zoo3's options, plus --conf-set {default,paper} (our shipped files)")
        else:
            try:
                rest = _train_argv(rest)
            except (ConfigError, UsageError) as e:
                print(f"sb3-ppodice-zoo: error: {e}", file=sys.stderr)
                return 2
    saved_argv = sys.argv
    sys.argv = [f"sb3-ppodice-zoo {command}", *rest]
    existing = _experiment_folders(rest) if command == "train" else set()
    missing_parents = [p for p in _experiment_parents(rest) if not p.exists()] if command == "train" else []
    try:
        train() if command == "train" else enjoy()
    except ConfigError as e:
        print(f"sb3-ppodice-zoo: error: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        # a value the model refuses (e.g. -params n_disc_steps:0): the zoo has made the run's folder by then
        if command != "train":
            raise
        for folder in _experiment_folders(rest) - existing:
            shutil.rmtree(folder, ignore_errors=True)
        for parent in missing_parents:  # innermost first: the folders the zoo created for this run only
            if parent.is_dir() and not any(parent.iterdir()):
                parent.rmdir()
        print(f"sb3-ppodice-zoo: error: {e}", file=sys.stderr)
        return 2
    except SystemExit as e:  # argparse errors and --help
        return e.code if isinstance(e.code, int) else 1
    finally:
        sys.argv = saved_argv
    return 0


if __name__ == "__main__":
    sys.exit(main())
