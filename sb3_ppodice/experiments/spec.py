"""
Sweep specs: a YAML file of plain data -> a validated :class:`SweepSpec` -> a list of :class:`RunSpec`.

A sweep spec names algorithms, envs, a grid of hyperparameters per algorithm, explicit seeds, the training
length, the evaluation protocol and the diagnostics switch. :func:`expand` turns it into one :class:`RunSpec`
per (algorithm, env, grid point, seed) with a deterministic run id ``algo/env/hash/seed_N``: the hash covers
the fully resolved configuration and the package version, so a resume never reuses a stale result.

Precedence of hyperparameters, frozen per run: code defaults < the selected entry of the hyperparameter file
(zoo semantics) < the algorithm's fixed ``hyperparams`` in the spec < the grid point < command-line overrides.

Everything here is pure (no folders, no argv) except :func:`load_spec`, which reads one file.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sb3_ppodice.experiments import integration, kinds
from sb3_ppodice.experiments.stats import smallest_p_value

__all__ = [
    "KINDS",
    "EvalSpec",
    "RunSpec",
    "SpecError",
    "SweepSpec",
    "as_mapping",
    "check_env",
    "check_keys",
    "expand",
    "is_int",
    "is_number",
    "load_spec",
    "parse_overrides",
    "parse_spec",
    "plan_summary",
    "positive_int",
    "string_hint",
]

_TOP_LEVEL_KEYS = {
    "name": "a short name for the sweep (used as the default output folder)",
    "description": "free text",
    "n_timesteps": "training length: a positive integer, or a mapping env id -> integer",
    "envs": "a non-empty list of gymnasium env ids",
    "seeds": "a non-empty list of distinct non-negative integers",
    "evaluation": "mapping with freq, n_episodes, deterministic",
    "diagnostics": "true or false",
    "algorithms": "mapping algorithm name -> {class, hyperparams_file, hyperparams, grid}",
    "thresholds": "mapping env id -> return for time-to-threshold",
    "comparisons": "mapping with baseline (algorithm name) and metric",
    "bootstrap": "mapping with n_resamples and seed",
    "kind": "sweep (default: algorithms x envs x grid x seeds) or stepsize_study (see the study block)",
    "study": "for kind stepsize_study: step_sizes, seed, optimizers, parameterisations, envs, threshold, ...",
}
#: Spec kinds: a plain grid sweep, or the step-size study (:mod:`sb3_ppodice.experiments.study`).
KINDS = ("sweep", *kinds.STUDY_KINDS)
_ALGO_KEYS = {
    "class": "dotted name of a BaseAlgorithm subclass (package.module:Class or package.module.Class)",
    "hyperparams_file": "path of a zoo-format YAML file (default: the shipped file)",
    "hyperparams": "mapping of fixed hyperparameters applied to every grid point",
    "grid": "mapping hyperparameter -> non-empty list of values",
}
_EVAL_KEYS = ("freq", "n_episodes", "deterministic")
_COMPARISON_METRICS = ("final_eval_return", "final_train_reward")
_SANITIZE = re.compile(r"[^A-Za-z0-9._-]+")


class SpecError(ValueError):
    """
    A sweep spec is invalid. Raised before any run starts; the message names the key and what is allowed.

    :param key: Dotted path of the offending key (``algorithms.ppo.grid.learning_rate[1]``)
    :param message: What is wrong and what is allowed
    :param source: The spec file, if any
    """

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key = key
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}key {key!r}: {message}")


@dataclass(frozen=True)
class EvalSpec:
    """
    Deterministic (by default) evaluation every ``freq`` timesteps for ``n_episodes`` episodes.

    :param freq: Timesteps between evaluations (counted over all envs)
    :param n_episodes: Episodes per evaluation
    :param deterministic: Use the deterministic action
    """

    freq: int = 10_000
    n_episodes: int = 10
    deterministic: bool = True


@dataclass(frozen=True)
class SweepSpec:
    """
    A validated sweep spec (plain data). Build it with :func:`parse_spec` or :func:`load_spec`.

    :param name: Short name
    :param algorithms: Algorithm name -> ``{"class", "hyperparams_file", "hyperparams", "grid"}``
    :param envs: Env ids
    :param seeds: Seeds, distinct
    :param n_timesteps: Env id -> training length
    :param evaluation: Evaluation protocol
    :param diagnostics: Attach the policy diagnostics callback
    :param thresholds: Env id -> return for time-to-threshold (overrides the built-in table)
    :param comparisons: ``{"baseline": algo, "metric": name}``
    :param bootstrap: ``{"n_resamples": int, "seed": int}``
    :param description: Free text
    :param source: The file it came from
    :param kind: ``"sweep"`` or ``"stepsize_study"``
    :param study: The validated study block (kind ``stepsize_study``; drawn step sizes included), else empty
    """

    name: str
    algorithms: dict[str, dict[str, Any]]
    envs: list[str]
    seeds: list[int]
    n_timesteps: dict[str, int]
    evaluation: EvalSpec = field(default_factory=EvalSpec)
    diagnostics: bool = False
    thresholds: dict[str, float] = field(default_factory=dict)
    comparisons: dict[str, Any] = field(default_factory=dict)
    bootstrap: dict[str, int] = field(default_factory=lambda: {"n_resamples": 2000, "seed": 0})
    description: str = ""
    source: str | None = None
    kind: str = "sweep"
    study: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """:return: Plain data (JSON/YAML-serialisable)"""
        return asdict(self)


@dataclass(frozen=True)
class RunSpec:
    """
    One training run, fully resolved and frozen. Plain data: :meth:`to_dict` / :meth:`from_dict` round-trip.

    :param sweep: The sweep's name
    :param algo: Algorithm name (as in the spec)
    :param algo_class: Dotted name of the algorithm class
    :param env_id: Gymnasium env id
    :param seed: Seed of the model and the envs
    :param n_timesteps: Training length
    :param hyperparams: The resolved entry (raw YAML-style values: ``lin_`` strings, dotted class names)
    :param point: The grid point (the keys that vary in the sweep) for grouping and plots
    :param evaluation: Evaluation protocol
    :param diagnostics: Attach the policy diagnostics callback
    :param hyperparams_source: Where the entry came from (file and selected entry, or ``builtin``)
    :param package_version: sb3-ppodice version, part of the hash
    :param config_hash: Hash of everything above except ``sweep`` and ``seed``
    :param stopping: Early stop of a step-size study run: ``{"threshold", "n_episodes", "max_iterations"}``
        (return lower bound, iteration cap); empty: train for ``n_timesteps`` (not part of the hash when empty,
        so plain sweeps keep their ids)
    """

    sweep: str
    algo: str
    algo_class: str
    env_id: str
    seed: int
    n_timesteps: int
    hyperparams: dict[str, Any]
    point: dict[str, Any]
    evaluation: EvalSpec
    diagnostics: bool
    hyperparams_source: str
    package_version: str
    config_hash: str = ""
    stopping: dict[str, Any] = field(default_factory=dict)

    @property
    def run_id(self) -> str:
        """``algo/env/hash/seed_N``: deterministic; also the run folder relative to the sweep folder."""
        return f"{_SANITIZE.sub('_', self.algo)}/{_SANITIZE.sub('_', self.env_id)}/{self.config_hash}/seed_{self.seed}"

    @property
    def config_label(self) -> str:
        """The grid point as ``key=value, ...`` (``defaults`` when the algorithm has no grid)."""
        return ", ".join(f"{key}={value}" for key, value in self.point.items()) or "defaults"

    def to_dict(self) -> dict[str, Any]:
        """:return: Plain data (JSON-serialisable)"""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """
        :param data: From :meth:`to_dict`
        :return: The run spec
        """
        values = dict(data)
        values["evaluation"] = EvalSpec(**values["evaluation"])
        return cls(**values)


# --------------------------------------------------------------------------------------------------------------------
# Parsing and validation


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def is_int(value: Any) -> bool:
    return (isinstance(value, int) and not isinstance(value, bool)) or (isinstance(value, float) and value.is_integer())


def string_hint(value: Any) -> str:
    if isinstance(value, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", value.strip()):
        return (
            f" (YAML 1.1 reads {value} as a string: write it with a dot and a signed exponent, e.g. 3.0e-4, "
            f"or !!float {value})"
        )
    return ""


def positive_int(value: Any, key: str, source: str | None) -> int:
    if not is_number(value) or not is_int(value) or value <= 0:
        raise SpecError(key, f"{value!r} is not a positive integer{string_hint(value)}", source)
    return int(value)


def check_keys(data: Mapping[str, Any], allowed: Mapping[str, str] | Sequence[str], where: str, source: str | None) -> None:
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), list(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SpecError(f"{where}{key}", f"unknown key{hint}; allowed: {sorted(allowed)}", source)


def as_mapping(value: Any, key: str, source: str | None) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise SpecError(key, f"expected a mapping, got {type(value).__name__} {value!r}", source)
    return dict(value)


def check_env(env_id: Any, key: str, source: str | None) -> str:
    if not isinstance(env_id, str) or not env_id:
        raise SpecError(key, f"{env_id!r} is not an env id (a string such as 'CartPole-v1')", source)
    known = integration.registered_envs(env_id)
    if env_id.split(":")[-1] not in known:
        close = difflib.get_close_matches(env_id.split(":")[-1], list(known), n=3)
        raise SpecError(key, f"unknown env {env_id!r}; close registered ids: {close or 'none'}", source)
    return env_id


def _check_hyperparam_value(
    algo: str, name: str, value: Any, defaults: Mapping[str, Any], key: str, source: str | None
) -> None:
    """Type check a hyperparameter against the constructor's default (number, bool, string) and the zoo keys."""
    if name not in defaults:
        close = difflib.get_close_matches(name, list(defaults), n=2)
        raise SpecError(key, f"{name!r} is not a hyperparameter of {algo!r} (did you mean {close}?)", source)
    expected = defaults[name]
    if expected is integration.NUMBER or (is_number(expected) and not isinstance(expected, bool)):
        schedule_ok = name in integration.SCHEDULE_KEYS and isinstance(value, str) and re.fullmatch(r"lin_\S+", value)
        if schedule_ok:
            try:
                float(value[4:])
            except ValueError:
                raise SpecError(key, f"{value!r}: lin_<value> needs a number after 'lin_'", source) from None
        elif not is_number(value):
            allowed = "a number" + (" or lin_<number>" if name in integration.SCHEDULE_KEYS else "")
            raise SpecError(key, f"{value!r} is a {type(value).__name__}; {allowed} is expected{string_hint(value)}", source)
        elif name in integration.INT_KEYS and not is_int(value):
            raise SpecError(key, f"{value!r} is not an integer", source)
    elif isinstance(expected, bool) and not isinstance(value, bool):
        raise SpecError(key, f"{value!r} is not a boolean (true/false)", source)
    elif expected is integration.MAPPING and not isinstance(value, Mapping):
        raise SpecError(key, f"{value!r} is not a mapping (no code in config: write policy_kwargs as a mapping)", source)


def _parse_algorithms(data: Any, source: str | None) -> dict[str, dict[str, Any]]:  # noqa: C901
    algorithms = as_mapping(data, "algorithms", source)
    if not algorithms:
        raise SpecError("algorithms", f"empty; name at least one of {sorted(integration.ALGORITHMS)}", source)
    parsed: dict[str, dict[str, Any]] = {}
    for algo, entry in algorithms.items():
        where = f"algorithms.{algo}"
        entry = {} if entry is None else as_mapping(entry, where, source)
        check_keys(entry, _ALGO_KEYS, where + ".", source)
        class_name = entry.get("class")
        if class_name is None:
            if algo not in integration.ALGORITHMS:
                close = difflib.get_close_matches(str(algo), list(integration.ALGORITHMS), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise SpecError(
                    where,
                    f"unknown algorithm {algo!r}{hint}; allowed: {sorted(integration.ALGORITHMS)} or set 'class'",
                    source,
                )
            class_name = integration.ALGORITHMS[algo]
        try:
            integration.algorithm_class(class_name)
        except (ImportError, AttributeError, TypeError, ValueError) as error:
            raise SpecError(where + ".class", f"cannot use {class_name!r}: {error}", source) from None
        defaults = integration.hyperparameter_defaults(class_name)
        fixed = as_mapping(entry.get("hyperparams") or {}, where + ".hyperparams", source)
        for name, value in fixed.items():
            _check_hyperparam_value(algo, name, value, defaults, f"{where}.hyperparams.{name}", source)
        grid_value = entry.get("grid", None)
        grid: dict[str, list[Any]] = {}
        if grid_value is not None or "grid" in entry:
            grid = as_mapping(grid_value, where + ".grid", source)
            if not grid:
                raise SpecError(
                    where + ".grid",
                    "empty grid: give at least one hyperparameter with a list of values, or omit 'grid'",
                    source,
                )
        for name, values in grid.items():
            key = f"{where}.grid.{name}"
            if not isinstance(values, list) or not values:
                raise SpecError(key, f"{values!r}: expected a non-empty list of values", source)
            seen: list[str] = []
            for index, value in enumerate(values):
                _check_hyperparam_value(algo, name, value, defaults, f"{key}[{index}]", source)
                canonical = json.dumps(value, sort_keys=True)
                if canonical in seen:
                    raise SpecError(f"{key}[{index}]", f"duplicate value {value!r}", source)
                seen.append(canonical)
            if name in fixed:
                raise SpecError(key, f"{name!r} is both fixed (hyperparams) and swept (grid): keep one", source)
        path = entry.get("hyperparams_file")
        if path is not None and (not isinstance(path, str) or not path):
            raise SpecError(where + ".hyperparams_file", f"{path!r} is not a file path", source)
        if path is not None and source is not None and not Path(path).is_absolute():
            path = str((Path(source).parent / path).resolve())
        if path is not None and not Path(path).is_file():
            raise SpecError(where + ".hyperparams_file", f"no such file {path!r}", source)
        parsed[str(algo)] = {"class": class_name, "hyperparams_file": path, "hyperparams": fixed, "grid": grid}
    return parsed


def parse_spec(data: Any, source: str | None = None) -> SweepSpec:  # noqa: C901
    """
    Validate a sweep spec (plain data, e.g. from ``yaml.safe_load``). Pure apart from registry look-ups.

    :param data: The spec
    :param source: The file it came from (for messages and relative hyperparameter files)
    :return: The validated spec
    :raises SpecError: Naming the key, the bad value and what is allowed
    """
    spec = as_mapping(data, "<top level>", source)
    check_keys(spec, _TOP_LEVEL_KEYS, "", source)
    spec, kind, study = _apply_kind(spec, source)
    for required in ("algorithms", "envs", "seeds", "n_timesteps"):
        if required not in spec:
            raise SpecError(required, f"missing; expected {_TOP_LEVEL_KEYS[required]}", source)
    name = spec.get("name", Path(source).stem if source else "sweep")
    if not isinstance(name, str) or not _SANITIZE.sub("", name) == name or not name:
        raise SpecError("name", f"{name!r}: use letters, digits, '.', '_' or '-'", source)

    envs = spec["envs"]
    if not isinstance(envs, list) or not envs:
        raise SpecError("envs", f"{envs!r}: expected a non-empty list of env ids", source)
    for index, env_id in enumerate(envs):
        check_env(env_id, f"envs[{index}]", source)
    if len(set(envs)) != len(envs):
        raise SpecError("envs", f"duplicate env ids in {envs}", source)

    seeds = spec["seeds"]
    if not isinstance(seeds, list) or not seeds:
        raise SpecError("seeds", f"{seeds!r}: expected a non-empty list of integers", source)
    for index, seed in enumerate(seeds):
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise SpecError(f"seeds[{index}]", f"{seed!r} is not a non-negative integer{string_hint(seed)}", source)
    duplicates = sorted({seed for seed in seeds if seeds.count(seed) > 1})
    if duplicates:
        raise SpecError("seeds", f"duplicate seeds {duplicates}: each seed must appear once", source)

    raw_steps = spec["n_timesteps"]
    if isinstance(raw_steps, Mapping):
        check_keys(raw_steps, envs, "n_timesteps.", source)
        missing = [env_id for env_id in envs if env_id not in raw_steps]
        if missing:
            raise SpecError("n_timesteps", f"no training length for {missing}", source)
        n_timesteps = {env_id: positive_int(raw_steps[env_id], f"n_timesteps.{env_id}", source) for env_id in envs}
    else:
        steps = positive_int(raw_steps, "n_timesteps", source)
        n_timesteps = {env_id: steps for env_id in envs}

    evaluation_data = as_mapping(spec.get("evaluation") or {}, "evaluation", source)
    check_keys(evaluation_data, _EVAL_KEYS, "evaluation.", source)
    evaluation = EvalSpec(
        freq=positive_int(evaluation_data.get("freq", EvalSpec.freq), "evaluation.freq", source),
        n_episodes=positive_int(evaluation_data.get("n_episodes", EvalSpec.n_episodes), "evaluation.n_episodes", source),
        deterministic=evaluation_data.get("deterministic", True),
    )
    if not isinstance(evaluation.deterministic, bool):
        raise SpecError("evaluation.deterministic", f"{evaluation.deterministic!r} is not true/false", source)
    diagnostics = spec.get("diagnostics", False)
    if not isinstance(diagnostics, bool):
        raise SpecError("diagnostics", f"{diagnostics!r} is not true/false", source)

    algorithms = _parse_algorithms(spec["algorithms"], source)
    plugin = kinds.study(kind)
    if plugin is not None:
        plugin.check_study_algorithms(algorithms, source)

    thresholds = as_mapping(spec.get("thresholds") or {}, "thresholds", source)
    check_keys(thresholds, envs, "thresholds.", source)
    for env_id, value in thresholds.items():
        if not is_number(value):
            raise SpecError(f"thresholds.{env_id}", f"{value!r} is not a number{string_hint(value)}", source)

    comparisons = as_mapping(spec.get("comparisons") or {}, "comparisons", source)
    check_keys(comparisons, ("baseline", "metric"), "comparisons.", source)
    baseline = comparisons.get("baseline", "ppodice" if "ppodice" in algorithms else next(iter(algorithms)))
    if baseline not in algorithms:
        raise SpecError(
            "comparisons.baseline", f"{baseline!r} is not one of the sweep's algorithms {sorted(algorithms)}", source
        )
    metric = comparisons.get("metric", "final_eval_return")
    if metric not in _COMPARISON_METRICS:
        raise SpecError("comparisons.metric", f"{metric!r}; allowed: {list(_COMPARISON_METRICS)}", source)

    bootstrap_data = as_mapping(spec.get("bootstrap") or {}, "bootstrap", source)
    check_keys(bootstrap_data, ("n_resamples", "seed"), "bootstrap.", source)
    bootstrap = {
        "n_resamples": positive_int(bootstrap_data.get("n_resamples", 2000), "bootstrap.n_resamples", source),
        "seed": int(bootstrap_data.get("seed", 0)) if is_int(bootstrap_data.get("seed", 0)) else -1,
    }
    if bootstrap["seed"] < 0:
        raise SpecError("bootstrap.seed", f"{bootstrap_data.get('seed')!r} is not a non-negative integer", source)
    description = spec.get("description", "")
    if not isinstance(description, str):
        raise SpecError("description", "expected a string", source)

    sweep = SweepSpec(
        name=name,
        algorithms=algorithms,
        envs=list(envs),
        seeds=list(seeds),
        n_timesteps=n_timesteps,
        evaluation=evaluation,
        diagnostics=diagnostics,
        thresholds={env_id: float(value) for env_id, value in thresholds.items()},
        comparisons={"baseline": baseline, "metric": metric},
        bootstrap=bootstrap,
        description=description,
        source=source,
        kind=kind,
        study=study,
    )
    _check_compatibility(sweep)
    return sweep


def _apply_kind(spec: dict[str, Any], source: str | None) -> tuple[dict[str, Any], str, dict[str, Any]]:
    """
    The spec's kind; for a step-size study, parse its ``study`` block and derive ``envs``, ``thresholds`` and
    ``diagnostics`` from it (each an error if also given, naming the key).

    :return: ``(spec, kind, study block)``, the spec completed for a study
    """
    kind = spec.get("kind", "sweep")
    if kind in kinds.ENGINES:
        raise SpecError("kind", f"{kind!r} has its own engine: run the spec with `sb3-ppodice sweep run`", source)
    if kind not in KINDS:
        raise SpecError("kind", f"{kind!r}; allowed: {[*KINDS, *kinds.ENGINES]}", source)
    plugin = kinds.study(kind)
    if plugin is None:
        if "study" in spec:
            raise SpecError("study", f"only allowed with a study kind: {list(kinds.STUDY_KINDS)}", source)
        return spec, kind, {}
    completed, study = plugin.complete_spec(spec, source)
    return completed, kind, study


def _check_compatibility(sweep: SweepSpec) -> None:
    """Action-space compatibility (e.g. TD3 needs Box actions), before any run starts."""
    for algo, entry in sweep.algorithms.items():
        for env_id in sweep.envs:
            problem = integration.incompatibility(entry["class"], env_id)
            if problem:
                raise SpecError(f"algorithms.{algo}", f"cannot run on {env_id!r}: {problem}", sweep.source)


def load_spec(path: str | Path) -> SweepSpec:
    """
    Read (``yaml.safe_load``) and validate a sweep spec file.

    :param path: The YAML file
    :return: The validated spec
    :raises SpecError: On any invalid key, naming it
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise SpecError("<file>", f"not valid YAML: {error}", str(path)) from None
    except OSError as error:
        raise SpecError("<file>", f"cannot read: {error}", str(path)) from None
    return parse_spec(data, source=str(path))


def parse_overrides(items: Sequence[str], sweep: SweepSpec) -> dict[str, dict[str, Any]]:
    """
    Parse command-line overrides ``[ALGO.]KEY=VALUE`` (VALUE read with ``yaml.safe_load``), validated like the spec.

    :param items: The ``--set`` arguments
    :param sweep: The spec (for the algorithm names and their hyperparameters)
    :return: Algorithm name -> {key: value}
    :raises SpecError: Naming the override
    """
    overrides: dict[str, dict[str, Any]] = {algo: {} for algo in sweep.algorithms}
    for item in items:
        if "=" not in item:
            raise SpecError(f"--set {item}", "expected [ALGO.]KEY=VALUE")
        target, text = item.split("=", 1)
        algo, _, name = target.rpartition(".")
        algos = [algo] if algo else list(sweep.algorithms)
        if algo and algo not in sweep.algorithms:
            raise SpecError(f"--set {item}", f"{algo!r} is not one of the sweep's algorithms {sorted(sweep.algorithms)}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise SpecError(f"--set {item}", f"value is not YAML: {error}") from None
        for one in algos:
            defaults = integration.hyperparameter_defaults(sweep.algorithms[one]["class"])
            _check_hyperparam_value(one, name, value, defaults, f"--set {item}", None)
            overrides[one][name] = value
    return overrides


# --------------------------------------------------------------------------------------------------------------------
# Expansion


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


def config_hash(run: Mapping[str, Any]) -> str:
    """
    :param run: A run's fields (``RunSpec.to_dict()``)
    :return: 10 hex digits of the SHA-256 of its canonical JSON, without ``sweep``, ``seed`` and the hash itself
    """
    payload = {key: value for key, value in run.items() if key not in ("sweep", "seed", "config_hash")}
    if not payload.get("stopping"):
        payload.pop("stopping", None)  # plain sweeps: the same ids as before the field existed
    return hashlib.sha256(_canonical(payload).encode()).hexdigest()[:10]


def expand(sweep: SweepSpec, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> list[RunSpec]:
    """
    One :class:`RunSpec` per (algorithm, env, grid point, seed), in that nesting order (deterministic).

    The selected entry of each algorithm's hyperparameter file is merged with the spec's fixed hyperparameters,
    the grid point and ``overrides`` (in that precedence) and validated by the zoo loader where available.

    :param sweep: A validated spec
    :param overrides: Command-line overrides (see :func:`parse_overrides`), applied last
    :return: The runs; ids are unique
    :raises SpecError: If a resolved configuration is invalid (naming the algorithm, env and key)
    """
    plugin = kinds.study(sweep.kind)
    if plugin is not None:
        return list(plugin.expand_study(sweep, overrides))
    version = integration.package_version()
    runs: list[RunSpec] = []
    for algo, entry in sweep.algorithms.items():
        grid: dict[str, list[Any]] = entry["grid"]
        names = list(grid)
        points = [dict(zip(names, values)) for values in itertools.product(*(grid[name] for name in names))]
        for env_id in sweep.envs:
            base, source = integration.load_entry(algo, entry["class"], env_id, entry["hyperparams_file"])
            for point in points:
                hyperparams = copy.deepcopy(base)
                hyperparams.update(copy.deepcopy(entry["hyperparams"]))
                hyperparams.update(copy.deepcopy(point))
                hyperparams.update(copy.deepcopy(dict((overrides or {}).get(algo, {}))))
                hyperparams["n_timesteps"] = sweep.n_timesteps[env_id]
                try:
                    hyperparams = integration.validate_hyperparams(algo, entry["class"], hyperparams, env_id)
                    integration.check_values(entry["class"], env_id, hyperparams)
                except ValueError as error:
                    raise SpecError(
                        f"algorithms.{algo}", f"on {env_id}, grid point {point or 'defaults'}: {error}", sweep.source
                    ) from None
                for seed in sweep.seeds:
                    run = RunSpec(
                        sweep=sweep.name,
                        algo=algo,
                        algo_class=entry["class"],
                        env_id=env_id,
                        seed=seed,
                        n_timesteps=sweep.n_timesteps[env_id],
                        hyperparams=hyperparams,
                        point=dict(point),
                        evaluation=sweep.evaluation,
                        diagnostics=sweep.diagnostics,
                        hyperparams_source=source,
                        package_version=version,
                    )
                    runs.append(RunSpec.from_dict({**run.to_dict(), "config_hash": config_hash(run.to_dict())}))
    ids = [run.run_id for run in runs]
    assert len(set(ids)) == len(ids), "run ids must be unique"
    return runs


# --------------------------------------------------------------------------------------------------------------------
# Dry run


def plan_summary(sweep: SweepSpec, runs: Sequence[RunSpec], workers: int, finished: int = 0, failed: int = 0) -> str:
    """
    The dry-run plan: runs per algorithm and env, timesteps, estimated cost, and the smallest p-value reachable.

    :param sweep: The spec
    :param runs: From :func:`expand`
    :param workers: Concurrent runs
    :param finished: Runs already finished in the output folder (skipped)
    :param failed: Runs already failed (kept unless retried)
    :return: Text
    """
    lines = [f"Sweep {sweep.name!r}: {len(runs)} runs"]
    plugin = kinds.study(sweep.kind)
    if plugin is not None:
        lines.extend(plugin.study_plan_lines(sweep, runs))
    else:
        n_configs = {
            algo: max(1, math.prod(len(values) for values in entry["grid"].values()))
            for algo, entry in sweep.algorithms.items()
        }
        lines.append(
            f"  {len(sweep.algorithms)} algorithms x {len(sweep.envs)} envs x configs {n_configs} x {len(sweep.seeds)} seeds "
            f"{sweep.seeds}"
        )
    lines.append(f"  {'algorithm':<10} {'env':<26} {'configs':>7} {'runs':>5} {'timesteps':>14} {'est. core-h':>11}")
    total_seconds = 0.0
    total_steps = 0
    for algo in sweep.algorithms:
        for env_id in sweep.envs:
            chosen = [run for run in runs if run.algo == algo and run.env_id == env_id]
            steps = sum(run.n_timesteps for run in chosen)
            seconds = sum(
                integration.estimate_seconds(run.algo_class, run.env_id, run.n_timesteps, run.evaluation) for run in chosen
            )
            total_seconds += seconds
            total_steps += steps
            n_hash = len({run.config_hash for run in chosen})
            lines.append(f"  {algo:<10} {env_id:<26} {n_hash:>7} {len(chosen):>5} {steps:>14,} {seconds / 3600:>11.2f}")
    to_run = max(0, len(runs) - finished - failed)
    lines.append(
        f"  total {total_steps:,} timesteps, about {total_seconds / 3600:.2f} core-hours "
        f"(rough, per-algorithm rates measured on a 2-core laptop); "
        f"wall time with {workers} worker(s): about {_duration(total_seconds / max(1, workers))}"
    )
    if finished or failed:
        lines.append(f"  already in the output folder: {finished} finished (skipped), {failed} failed; {to_run} to run")
    n_seeds = len(sweep.seeds)
    p_min = smallest_p_value(n_seeds, n_seeds)
    n_family = len(sweep.envs) * max(0, len(sweep.algorithms) - 1)
    holm = min(1.0, p_min * max(1, n_family))
    lines.append(
        f"  statistics: {n_seeds} seeds per configuration: the smallest two-sided Mann-Whitney p-value is {p_min:.4g}"
        + (f" ({holm:.4g} after Holm over the {n_family} pre-declared comparisons)" if n_family > 1 else "")
    )
    if holm >= 0.05:
        enough = next(n for n in range(2, 50) if smallest_p_value(n, n) * max(1, n_family) < 0.05)
        lines.append(f"  note: p < 0.05 is unreachable with {n_seeds} seeds; {enough} seeds would make it reachable")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
