"""
Planning a sweep: spec file -> validated :class:`~sb3_ppodice.experiments.spec.SweepSpec` -> one ``RunSpec`` per run,
and the dry-run plan. Hyperparameter precedence: code defaults < the hyperparameter file's selected entry < the spec's
fixed ``hyperparams`` < the grid point < command-line overrides; all are checked (the zoo loader's rules, then the
algorithm's constructor) before anything runs.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from sb3_ppodice.experiments import config, integration, kinds, spec_checks
from sb3_ppodice.experiments.progress import duration
from sb3_ppodice.experiments.reference import load_reference
from sb3_ppodice.experiments.spec import (
    AlgorithmBlock,
    BootstrapBlock,
    ComparisonsBlock,
    EvalSpec,
    EvaluationBlock,
    ReferenceBlock,
    RunSpec,
    SpecError,
    SweepFile,
    SweepSpec,
    config_hash,
    safe_name,
)
from sb3_ppodice.experiments.stats import smallest_p_value

__all__ = ["configuration_runs", "expand", "load_spec", "parse_overrides", "parse_spec", "plan_summary"]


def _check_hyperparam(algo: str, class_name: str, name: str, value: Any, key: str, source: str | None) -> None:
    """Check one hyperparameter with the zoo loader's rules; a :class:`SpecError` names ``key`` (the spec's)."""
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
                hint = spec_checks.did_you_mean(str(algo), list(integration.ALGORITHMS))
                allowed = f"allowed: {sorted(integration.ALGORITHMS)} or set 'class'"
                raise SpecError(where, f"unknown algorithm {algo!r}{hint}; {allowed}", source)
            class_name = integration.ALGORITHMS[algo]
        try:
            integration.algorithm_class(class_name)
        except (ImportError, AttributeError, TypeError, ValueError) as error:
            raise SpecError(where + ".class", f"cannot use {class_name!r}: {error}", source) from None
        fixed = dict(block.hyperparams or {})
        for name, value in fixed.items():
            _check_hyperparam(algo, class_name, name, value, f"{where}.hyperparams.{name}", source)
        if block.grid is not None and not block.grid:
            raise SpecError(
                where + ".grid", "empty grid: give at least one hyperparameter with a list of values, or omit 'grid'", source
            )
        grid = {name: list(values) for name, values in (block.grid or {}).items()}
        for name, values in grid.items():
            key = f"{where}.grid.{name}"
            seen: list[str] = []
            for index, value in enumerate(values):
                _check_hyperparam(algo, class_name, name, value, f"{key}[{index}]", source)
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
        steps = spec_checks.positive_int(raw, "n_timesteps", source)
        return {env_id: steps for env_id in envs}
    spec_checks.check_keys(raw, envs, "n_timesteps.", source)
    missing = [env_id for env_id in envs if env_id not in raw]
    if missing:
        raise SpecError("n_timesteps", f"no training length for {missing}", source)
    return {env_id: spec_checks.positive_int(raw[env_id], f"n_timesteps.{env_id}", source) for env_id in envs}


def parse_spec(data: Any, source: str | None = None) -> SweepSpec:
    """
    Validate a sweep spec: its form by :class:`SweepFile`, then what needs the registries (envs, classes, values).

    :param data: The spec (plain data, e.g. from ``yaml.safe_load``)
    :param source: The file it came from (for messages and relative hyperparameter files)
    :return: The validated spec
    :raises SpecError: Naming the key, the bad value and what is allowed
    """
    spec = spec_checks.as_mapping(data, "<top level>", source)
    spec_checks.check_keys(spec, spec_checks.allowed_keys(()), "", source)
    kind, allowed = spec.get("kind", "sweep"), [*kinds.harness_kinds(), *kinds.engine_kinds()]
    if not isinstance(kind, str):
        raise SpecError("kind", f"{kind!r} is not a string; allowed: {allowed}", source)
    if kind in kinds.engine_kinds():
        raise SpecError("kind", f"{kind!r} has its own engine: run the spec with `sb3-ppodice sweep run`", source)
    if kind not in kinds.harness_kinds():
        raise SpecError("kind", f"{kind!r}; allowed: {allowed}", source)
    plugin = kinds.study(kind)
    study: dict[str, Any] = {}
    if plugin is not None:  # the study block completes the spec (envs, thresholds, ...)
        spec, study = plugin.complete_spec(spec, source)
    elif "study" in spec:
        raise SpecError("study", f"only allowed with a study kind: {list(kinds.study_kinds())}", source)
    try:
        typed = SweepFile.model_validate(spec)
    except ValidationError as error:
        raise spec_checks.validation_error(error, source) from None
    if typed.checkpoint_freq is not None and plugin is not None:
        raise SpecError(
            "checkpoint_freq",
            f"{typed.checkpoint_freq}: only for kind 'sweep' (a study's runs are short), not {kind!r}",
            source,
        )
    name = typed.name if typed.name is not None else Path(source).stem if source else "sweep"
    if not name or safe_name(name) != name:
        raise SpecError("name", f"{name!r}: use letters, digits, '.', '_' or '-'", source)
    envs = list(typed.envs)
    for index, env_id in enumerate(envs):
        spec_checks.check_env(env_id, f"envs[{index}]", source)
    if len(set(envs)) != len(envs):
        raise SpecError("envs", f"duplicate env ids in {envs}", source)
    seeds = list(typed.seeds)
    duplicates = sorted({seed for seed in seeds if seeds.count(seed) > 1})
    if duplicates:
        raise SpecError("seeds", f"duplicate seeds {duplicates}: each seed must appear once", source)
    n_timesteps = _training_lengths(typed.n_timesteps, envs, source)
    algorithms = _parse_algorithms(typed.algorithms, source)
    if plugin is not None:
        plugin.check_study_algorithms(algorithms, source)
    thresholds = dict(typed.thresholds or {})
    spec_checks.check_keys(thresholds, envs, "thresholds.", source)
    comparisons = typed.comparisons or ComparisonsBlock()
    baseline = comparisons.baseline
    if baseline is None:
        baseline = "ppodice" if "ppodice" in algorithms else next(iter(algorithms))
    if baseline not in algorithms:
        raise SpecError(
            "comparisons.baseline", f"{baseline!r} is not one of the sweep's algorithms {sorted(algorithms)}", source
        )
    _check_compatibility(algorithms, envs, source)
    return SweepSpec(
        name=name,
        algorithms=algorithms,
        envs=envs,
        seeds=seeds,
        n_timesteps=n_timesteps,
        evaluation=EvalSpec(**(typed.evaluation or EvaluationBlock()).model_dump()),
        diagnostics=typed.diagnostics,
        thresholds={env_id: float(value) for env_id, value in thresholds.items()},
        comparisons={"baseline": baseline, "metric": comparisons.metric},
        bootstrap=(typed.bootstrap or BootstrapBlock()).model_dump(),
        description=typed.description,
        source=source,
        kind=kind,
        study=study,
        checkpoint_freq=int(typed.checkpoint_freq or 0),
        reference=_reference(typed.reference, envs, list(algorithms), source),
    )


def _reference(block: ReferenceBlock | None, envs: list[str], algorithms: list[str], source: str | None) -> dict[str, Any]:
    """The ``reference`` block with its file's rows (the file is relative to the spec), or ``{}``."""
    if block is None:
        return {}
    path = Path(block.file)
    if not path.is_absolute() and source:
        path = Path(source).parent / path
    return {"source": block.source, "file": block.file, "values": load_reference(path, envs, algorithms, source)}


def _check_compatibility(algorithms: Mapping[str, Mapping[str, Any]], envs: Sequence[str], source: str | None) -> None:
    """Action-space compatibility (e.g. TD3 needs Box actions), before any run starts."""
    for algo, entry in algorithms.items():
        for env_id in envs:
            problem = integration.incompatibility(entry["class"], env_id)
            if problem:
                raise SpecError(f"algorithms.{algo}", f"cannot run on {env_id!r}: {problem}", source)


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
            _check_hyperparam(one, sweep.algorithms[one]["class"], name, value, f"--set {item}", None)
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
    Check one resolved configuration (the zoo loader's rules, then the algorithm's constructor); make its runs.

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
            checkpoint_freq=sweep.checkpoint_freq,
        )
        runs.append(RunSpec.from_dict({**run.to_dict(), "config_hash": config_hash(run.to_dict())}))
    return runs


def expand(sweep: SweepSpec, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> list[RunSpec]:
    """
    One :class:`RunSpec` per (algorithm, env, grid point, seed), in that nesting order.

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
        points = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
        extra = (overrides or {}).get(algo, {})
        for env_id in sweep.envs:
            base, source = integration.load_entry(algo, entry["class"], env_id, entry["hyperparams_file"])
            for point in points:
                merged = {**base, **entry["hyperparams"], **point, **extra, "n_timesteps": sweep.n_timesteps[env_id]}
                hyperparams = copy.deepcopy(merged)
                runs += configuration_runs(sweep, algo, env_id, hyperparams, point, source, version)
    ids = [run.run_id for run in runs]
    assert len(set(ids)) == len(ids), "run ids must be unique"
    return runs


#: A dry run whose wall time is above this (one week) says how to run the sweep on a Ray cluster
FAR_BEYOND_ONE_MACHINE_S = 7 * 24 * 3600.0


def plan_summary(
    sweep: SweepSpec,
    runs: Sequence[RunSpec],
    workers: int,
    finished: int = 0,
    failed: int = 0,
    left: Sequence[RunSpec] = (),
    measured: Mapping[str, float] | None = None,
    resumed: Mapping[str, int] | None = None,
) -> str:
    """
    The dry-run plan: runs per algorithm and env, timesteps, estimated cost, and the smallest p-value reachable.

    :param sweep: The spec
    :param runs: From :func:`expand`
    :param workers: Concurrent runs
    :param finished: Runs already finished in the output folder (skipped)
    :param failed: Runs already failed (kept unless retried)
    :param left: The runs still to run (for the time left of a resumed sweep)
    :param measured: Config hash -> wall time (s) of its finished runs, preferred to the rates for ``left``
    :param resumed: Run id -> timesteps of the checkpoint a run of ``left`` resumes from; only the rest is counted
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
    width = max([10, *map(len, sweep.algorithms)])
    lines.append(f"  {'algorithm':<{width}} {'env':<26} {'configs':>7} {'runs':>5} {'timesteps':>14} {'est. core-h':>11}")
    costs = [integration.estimate_run_seconds(run) for run in runs]
    total_seconds = 0.0
    for algo in sweep.algorithms:
        for env_id in sweep.envs:
            chosen = [(run, cost) for run, cost in zip(runs, costs) if run.algo == algo and run.env_id == env_id]
            seconds = sum(cost for _, cost in chosen)
            total_seconds += seconds
            steps = sum(run.n_timesteps for run, _ in chosen)
            n_hash = len({run.config_hash for run, _ in chosen})
            lines.append(f"  {algo:<{width}} {env_id:<26} {n_hash:>7} {len(chosen):>5} {steps:>14,} {seconds / 3600:>11.2f}")
    total_steps = sum(run.n_timesteps for run in runs)
    wall = max(max(costs, default=0.0), total_seconds / max(1, workers))
    to_run = max(0, len(runs) - finished - failed)
    lines.append(
        f"  total {total_steps:,} timesteps, about {total_seconds / 3600:.2f} core-hours "
        f"(rough, per-algorithm rates measured on a 2-core laptop); "
        f"wall time with {workers} worker(s): about {duration(wall)}"
    )
    if wall > FAR_BEYOND_ONE_MACHINE_S:
        lines.append(
            "  far beyond one machine: run it on a Ray cluster, one CPU per run (docs/experiments.md, 'Ray clusters'):\n"
            f"    sb3-ppodice sweep run {sweep.source or 'SPEC'} --executor ray --address auto --return-files --out DIR"
        )
    if finished or failed:
        lines.append(f"  already in the output folder: {finished} finished (skipped), {failed} failed; {to_run} to run")
    resumed = resumed or {}
    if (finished or failed or resumed) and left:
        rates = {run.run_id: cost for run, cost in zip(runs, costs)}
        measured = measured or {}
        left_seconds = [
            measured.get(run.config_hash, rates.get(run.run_id, 0.0))
            * (1.0 - min(resumed.get(run.run_id, 0), run.n_timesteps) / max(1, run.n_timesteps))
            for run in left
        ]
        n_measured = sum(run.config_hash in measured for run in left)
        n_resumed = sum(run.run_id in resumed for run in left)
        wall_left = max(max(left_seconds), sum(left_seconds) / max(1, workers))
        lines.append(
            f"  left: {len(left)} runs, about {duration(wall_left)} with {workers} "
            f"worker(s) ({n_measured} of them from the wall times of this folder's finished runs of the same "
            "configuration, the rest from the rates above"
            + (f"; {n_resumed} resume from a checkpoint and count only the timesteps after it" if n_resumed else "")
            + ")"
        )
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
