"""
Planning a sweep: a spec file -> a validated :class:`~sb3_ppodice.experiments.spec.SweepSpec` (:func:`load_spec`,
:func:`parse_spec`) -> one :class:`~sb3_ppodice.experiments.spec.RunSpec` per run (:func:`expand`), and the
dry-run plan (:func:`plan_summary`). Study kinds plug in through :mod:`sb3_ppodice.experiments.kinds`.

Precedence of hyperparameters, frozen per run: code defaults < the selected entry of the hyperparameter file
(zoo semantics) < the algorithm's fixed ``hyperparams`` in the spec < the grid point < command-line overrides.
Every hyperparameter is checked by :mod:`sb3_ppodice.common.config` (the zoo loader's rules), and every resolved
configuration by the algorithm's own constructor, before anything runs.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from sb3_ppodice.common import config
from sb3_ppodice.experiments import integration, kinds
from sb3_ppodice.experiments.spec import (
    KINDS,
    AlgorithmBlock,
    BootstrapBlock,
    ComparisonsBlock,
    EvalSpec,
    EvaluationBlock,
    RunSpec,
    SpecError,
    SweepFile,
    SweepSpec,
    config_hash,
    safe_name,
)
from sb3_ppodice.experiments.spec_checks import (
    allowed_keys,
    as_mapping,
    check_env,
    check_keys,
    positive_int,
    validation_error,
)
from sb3_ppodice.experiments.stats import smallest_p_value

__all__ = ["check_hyperparam", "configuration_runs", "expand", "load_spec", "parse_overrides", "parse_spec", "plan_summary"]


def check_hyperparam(algo: str, class_name: str, name: str, value: Any, key: str, source: str | None) -> None:
    """
    Check one hyperparameter with the zoo loader's own rules (:func:`sb3_ppodice.common.config.check_value`, the
    package's only hyperparameter checks), naming the spec's key.

    :param algo: Algorithm name in the spec
    :param class_name: Its class
    :param name: The hyperparameter
    :param value: Its value
    :param key: The dotted spec key (``algorithms.ppo.grid.learning_rate[1]``)
    :param source: The spec file
    :raises SpecError: Naming the key, the value and what is allowed
    """
    try:
        config.check_value(class_name, name, value)
    except config.ConfigError as error:  # a nested key (policy_kwargs.net_arch) goes on the spec's key
        nested = error.key[len(name) :] if error.key and error.key.startswith(name + ".") else ""
        raise SpecError(key + nested, f"{algo}: {error.message}", source) from None


def _parse_algorithms(blocks: Mapping[str, AlgorithmBlock | None], source: str | None) -> dict[str, dict[str, Any]]:
    """Resolve each algorithm's class, check its hyperparameters and grid values, and resolve its file path."""
    parsed: dict[str, dict[str, Any]] = {}
    for algo, block in blocks.items():
        where = f"algorithms.{algo}"
        block = block or AlgorithmBlock()
        class_name = block.class_name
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
        fixed = dict(block.hyperparams or {})
        for name, value in fixed.items():
            check_hyperparam(algo, class_name, name, value, f"{where}.hyperparams.{name}", source)
        if block.grid is not None and not block.grid:
            raise SpecError(
                where + ".grid", "empty grid: give at least one hyperparameter with a list of values, or omit 'grid'", source
            )
        grid = {name: list(values) for name, values in (block.grid or {}).items()}
        for name, values in grid.items():
            key = f"{where}.grid.{name}"
            seen: list[str] = []
            for index, value in enumerate(values):
                check_hyperparam(algo, class_name, name, value, f"{key}[{index}]", source)
                canonical = json.dumps(value, sort_keys=True)
                if canonical in seen:
                    raise SpecError(f"{key}[{index}]", f"duplicate value {value!r}", source)
                seen.append(canonical)
            if name in fixed:
                raise SpecError(key, f"{name!r} is both fixed (hyperparams) and swept (grid): keep one", source)
        path = block.hyperparams_file
        if path is not None and source is not None and not Path(path).is_absolute():
            path = str((Path(source).parent / path).resolve())
        if path is not None and not Path(path).is_file():
            raise SpecError(where + ".hyperparams_file", f"no such file {path!r}", source)
        parsed[str(algo)] = {"class": class_name, "hyperparams_file": path, "hyperparams": fixed, "grid": grid}
    return parsed


def _training_lengths(raw: Any, envs: Sequence[str], source: str | None) -> dict[str, int]:
    """``n_timesteps``: one positive integer for every env, or one per env."""
    if not isinstance(raw, Mapping):
        steps = positive_int(raw, "n_timesteps", source)
        return {env_id: steps for env_id in envs}
    check_keys(raw, envs, "n_timesteps.", source)
    missing = [env_id for env_id in envs if env_id not in raw]
    if missing:
        raise SpecError("n_timesteps", f"no training length for {missing}", source)
    return {env_id: positive_int(raw[env_id], f"n_timesteps.{env_id}", source) for env_id in envs}


def parse_spec(data: Any, source: str | None = None) -> SweepSpec:
    """
    Validate a sweep spec (plain data, e.g. from ``yaml.safe_load``): its form by :class:`SweepFile`, then what
    needs the registries (env ids, algorithm classes, hyperparameters). Pure apart from registry look-ups.

    :param data: The spec
    :param source: The file it came from (for messages and relative hyperparameter files)
    :return: The validated spec
    :raises SpecError: Naming the key, the bad value and what is allowed
    """
    spec = as_mapping(data, "<top level>", source)
    check_keys(spec, allowed_keys(()), "", source)
    spec, kind, study = _apply_kind(spec, source)
    try:
        typed = SweepFile.model_validate(spec)
    except ValidationError as error:
        raise validation_error(error, source) from None
    name = typed.name if typed.name is not None else Path(source).stem if source else "sweep"
    if not name or safe_name(name) != name:
        raise SpecError("name", f"{name!r}: use letters, digits, '.', '_' or '-'", source)
    envs = list(typed.envs)
    for index, env_id in enumerate(envs):
        check_env(env_id, f"envs[{index}]", source)
    if len(set(envs)) != len(envs):
        raise SpecError("envs", f"duplicate env ids in {envs}", source)
    seeds = list(typed.seeds)
    duplicates = sorted({seed for seed in seeds if seeds.count(seed) > 1})
    if duplicates:
        raise SpecError("seeds", f"duplicate seeds {duplicates}: each seed must appear once", source)
    n_timesteps = _training_lengths(typed.n_timesteps, envs, source)
    evaluation = typed.evaluation or EvaluationBlock()
    algorithms = _parse_algorithms(typed.algorithms, source)
    plugin = kinds.study(kind)
    if plugin is not None:
        plugin.check_study_algorithms(algorithms, source)
    thresholds = dict(typed.thresholds or {})
    check_keys(thresholds, envs, "thresholds.", source)
    comparisons = typed.comparisons or ComparisonsBlock()
    baseline = comparisons.baseline
    if baseline is None:
        baseline = "ppodice" if "ppodice" in algorithms else next(iter(algorithms))
    if baseline not in algorithms:
        raise SpecError(
            "comparisons.baseline", f"{baseline!r} is not one of the sweep's algorithms {sorted(algorithms)}", source
        )
    bootstrap = typed.bootstrap or BootstrapBlock()
    sweep = SweepSpec(
        name=name,
        algorithms=algorithms,
        envs=envs,
        seeds=seeds,
        n_timesteps=n_timesteps,
        evaluation=EvalSpec(**evaluation.model_dump()),
        diagnostics=typed.diagnostics,
        thresholds={env_id: float(value) for env_id, value in thresholds.items()},
        comparisons={"baseline": baseline, "metric": comparisons.metric},
        bootstrap=bootstrap.model_dump(),
        description=typed.description,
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
    if not isinstance(kind, str):
        raise SpecError("kind", f"{kind!r} is not a string; allowed: {[*KINDS, *kinds.ENGINES]}", source)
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
            check_hyperparam(one, sweep.algorithms[one]["class"], name, value, f"--set {item}", None)
            overrides[one][name] = value
    return overrides


def configuration_runs(
    sweep: SweepSpec,
    algo: str,
    env_id: str,
    hyperparams: dict[str, Any],
    point: Mapping[str, Any],
    source: str,
    version: str,
    diagnostics: bool | None = None,
    stopping: Mapping[str, Any] | None = None,
) -> list[RunSpec]:
    """
    Check one resolved configuration, by the zoo loader's rules and then by the algorithm's own constructor (on
    the env's spaces, without networks or training), and make its runs, one per seed.

    :param sweep: The spec
    :param algo: Algorithm name
    :param env_id: Env id
    :param hyperparams: The merged entry
    :param point: What varies in the sweep (grid point, or the study's step size, optimiser, ...)
    :param source: Where the entry came from
    :param version: The package version (part of the hash)
    :param diagnostics: Attach the diagnostics callback (default: the spec's switch)
    :param stopping: A study's stopping rule (empty: train for ``n_timesteps``)
    :return: The runs, with their hashes
    :raises SpecError: Naming the algorithm, the env, the configuration and what was refused
    """
    class_name = sweep.algorithms[algo]["class"]
    try:
        hyperparams = integration.validate_hyperparams(algo, class_name, hyperparams, env_id)
        integration.check_values(class_name, env_id, hyperparams)
    except ValueError as error:
        where = f"grid point {dict(point) or 'defaults'}" if sweep.kind == "sweep" else str(dict(point))
        raise SpecError(f"algorithms.{algo}", f"on {env_id}, {where}: {error}", sweep.source) from None
    runs = []
    for seed in sweep.seeds:
        run = RunSpec(
            sweep=sweep.name,
            algo=algo,
            algo_class=class_name,
            env_id=env_id,
            seed=seed,
            n_timesteps=sweep.n_timesteps[env_id],
            hyperparams=hyperparams,
            point=dict(point),
            evaluation=sweep.evaluation,
            diagnostics=sweep.diagnostics if diagnostics is None else diagnostics,
            hyperparams_source=source,
            package_version=version,
            stopping=dict(stopping or {}),
        )
        runs.append(RunSpec.from_dict({**run.to_dict(), "config_hash": config_hash(run.to_dict())}))
    return runs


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
                runs += configuration_runs(sweep, algo, env_id, hyperparams, point, source, version)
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
    costs = [integration.estimate_seconds(run.algo_class, run.env_id, run.n_timesteps, run.evaluation) for run in runs]
    longest = max(costs, default=0.0)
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
        f"wall time with {workers} worker(s): about {_duration(max(longest, total_seconds / max(1, workers)))}"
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
