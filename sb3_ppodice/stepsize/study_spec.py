"""
The step-size study's spec block (``kind: stepsize_study``) and its expansion: one ordinary harness run per
algorithm x parameterisation x optimiser x log-uniform step size x seed, each stopped by the return lower bound
(:class:`~sb3_ppodice.common.callbacks.StopTrainingOnRewardLowerBound`) or an iteration / timestep cap.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BeforeValidator, Field, ValidationError

from sb3_ppodice.experiments import config, integration
from sb3_ppodice.experiments.plan import configuration_runs
from sb3_ppodice.experiments.spec import Block, Count, RunSpec, SpecError, SweepSpec, whole_number
from sb3_ppodice.experiments.spec_checks import as_mapping, check_env, validation_error
from sb3_ppodice.stepsize.reinforce import study_rmsprop_kwargs

__all__ = [
    "OPTIMIZERS",
    "PARAMETERISATIONS",
    "StepSizes",
    "StudyBlock",
    "check_study_algorithms",
    "complete_spec",
    "expand_study",
    "log_uniform_step_sizes",
    "study_plan_lines",
]

#: Optimiser name -> the class PPO / PPODICE get as ``policy_kwargs.optimizer_class`` (REINFORCE: ``optimizer``).
OPTIMIZERS: dict[str, str] = {"sgd": "torch.optim.SGD", "rmsprop": "torch.optim.RMSprop", "adam": "torch.optim.Adam"}

#: Parameterisation -> the policy (alias or dotted class), the action space it needs and the default env.
PARAMETERISATIONS: dict[str, dict[str, str]] = {
    "softmax": {"policy": "MlpPolicy", "action_space": "Discrete", "env": "sb3_ppodice/TwoGoalDiscrete-v0"},
    "squashed_gaussian": {
        "policy": "sb3_ppodice.stepsize.policies.SquashedGaussianActorCriticPolicy",
        "action_space": "Box",
        "env": "sb3_ppodice/TwoGoal-v0",
    },
}

_Optimizer = Literal["sgd", "rmsprop", "adam"]
_Parameterisation = Literal["softmax", "squashed_gaussian"]
_StepSize = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class StepSizes(Block):
    """``study.step_sizes``: ``n`` step sizes drawn log-uniformly in ``[low, high]``."""

    low: _StepSize = Field(description="the smallest step size (> 0)")
    high: _StepSize = Field(description="the largest step size (> low)")
    n: Count = Field(description="how many step sizes")


class StudyBlock(Block):
    """The ``study`` block of a ``kind: stepsize_study`` spec."""

    step_sizes: StepSizes = Field(description="mapping {low, high, n}: n step sizes drawn log-uniformly in [low, high]")
    seed: Annotated[int, BeforeValidator(whole_number), Field(ge=0)] = Field(0, description="seed of the step-size draws")
    optimizers: Annotated[list[_Optimizer], Field(min_length=1)] = Field(["adam"], description="optimisers, each a panel")
    parameterisations: Annotated[list[_Parameterisation], Field(min_length=1)] = Field(
        ["softmax"], description="policies: softmax on a Discrete env, squashed_gaussian on a Box env"
    )
    envs: dict[_Parameterisation, str] | None = Field(
        None, description="parameterisation -> env id (default: TwoGoalDiscrete for softmax, TwoGoal for squashed_gaussian)"
    )
    threshold: Annotated[float, Field(allow_inf_nan=False)] = Field(
        description="return threshold of the lower-bound rule mean - 3 sd / sqrt(n) >= threshold"
    )
    n_episodes: Annotated[int, BeforeValidator(whole_number), Field(ge=2)] = Field(
        20, description="n, the number of most recent training episodes in the lower bound"
    )
    max_iterations: Count | None = Field(
        None, description="iteration cap (policy updates per run); null: only the timestep cap"
    )


# Hyperparameters the study sets itself (per run), so a spec or --set may not.
_SET_BY_STUDY = ("learning_rate", "policy", "optimizer")


def log_uniform_step_sizes(low: float, high: float, n: int, seed: int) -> list[float]:
    """
    ``n`` step sizes drawn log-uniformly in ``[low, high]`` with ``numpy.random.default_rng(seed)``, each rounded to
    4 significant digits (readable run labels) and kept inside the range.

    :param low: Smallest step size, > 0
    :param high: Largest step size, > low
    :param n: Number of draws, >= 1
    :param seed: Seed of the generator
    :return: The step sizes, ascending
    """
    if not 0 < low < high:
        raise ValueError(f"need 0 < low < high, got low={low!r}, high={high!r}")
    if n < 1:
        raise ValueError(f"n={n!r}: need at least one step size")
    u = np.sort(np.random.default_rng(seed).uniform(size=n))
    values = np.exp(math.log(low) + u * (math.log(high) - math.log(low)))
    return [min(high, max(low, float(f"{value:.4g}"))) for value in values]


def complete_spec(spec: dict[str, Any], source: str | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """
    Validate a ``stepsize_study`` spec's ``study`` block (:class:`StudyBlock`), draw its step sizes and derive the
    spec's ``envs``, ``thresholds`` and ``diagnostics`` from it.

    :param spec: The spec (plain data)
    :param source: The spec file, for messages
    :return: ``(the spec completed, the study block)``, the block as plain data with its defaults filled in, its
        ``envs`` and ``learning_rates`` (the drawn step sizes)
    :raises SpecError: Naming the key (``study.step_sizes.high``, ``study.optimizers[1]``, ``envs`` if given, ...)
    """
    if "study" not in spec:
        raise SpecError("study", "missing: kind stepsize_study needs a study block", source)
    for key, why in (("envs", "study.parameterisations and study.envs"), ("thresholds", "study.threshold")):
        if key in spec:
            raise SpecError(key, f"not allowed in a stepsize_study: it is derived from {why}", source)
    if spec.get("diagnostics", True) is not True:
        raise SpecError("diagnostics", "a stepsize_study records the entropy trace: diagnostics must be true", source)
    try:
        study = StudyBlock.model_validate(as_mapping(spec["study"], "study", source))
    except ValidationError as error:
        raise validation_error(error, source, StudyBlock, ("study",)) from None
    steps = study.step_sizes
    if not steps.high > steps.low:
        raise SpecError("study.step_sizes.high", f"{steps.high!r} must be greater than low ({steps.low!r})", source)
    for key in ("optimizers", "parameterisations"):
        names = getattr(study, key)
        if len(set(names)) != len(names):
            raise SpecError(f"study.{key}", f"duplicates in {names}", source)
    envs = {name: (study.envs or {}).get(name, PARAMETERISATIONS[name]["env"]) for name in study.parameterisations}
    for name, env_id in envs.items():
        check_env(env_id, f"study.envs.{name}", source)
        kind, needed = integration.action_space_kind(env_id), PARAMETERISATIONS[name]["action_space"]
        if kind != needed:
            raise SpecError(f"study.envs.{name}", f"{name} needs a {needed} action space, {env_id} has {kind}", source)
    if len(set(envs.values())) != len(envs):
        raise SpecError("study.envs", "each parameterisation needs its own env", source)
    learning_rates = log_uniform_step_sizes(steps.low, steps.high, steps.n, study.seed)
    if len(set(learning_rates)) != steps.n:
        raise SpecError("study.step_sizes", f"{steps.n} draws collide after rounding: widen [low, high] or lower n", source)
    env_ids = list(dict.fromkeys(envs.values()))
    completed = {**spec, "envs": env_ids, "diagnostics": True, "thresholds": dict.fromkeys(env_ids, study.threshold)}
    return completed, {**study.model_dump(), "envs": envs, "learning_rates": learning_rates}


def check_study_algorithms(algorithms: Mapping[str, Mapping[str, Any]], source: str | None = None) -> None:
    """
    Check ``algorithms``: on-policy only, no ``grid``, none of what the study sets (learning_rate, policy, optimiser).

    :param algorithms: Parsed ``algorithms`` block
    :param source: The spec file, for messages
    :raises SpecError: Naming the key
    """
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    for algo, entry in algorithms.items():
        where = f"algorithms.{algo}"
        if not issubclass(integration.algorithm_class(entry["class"]), OnPolicyAlgorithm):
            raise SpecError(where, "a stepsize_study needs an on-policy algorithm (e.g. ppo, ppodice, reinforce)", source)
        if entry.get("grid"):
            raise SpecError(where + ".grid", "not allowed in a stepsize_study: the study sweeps the step size", source)
        for name, value in entry.get("hyperparams", {}).items():
            _check_not_study_key(name, value, f"{where}.hyperparams.{name}", source)


def _check_not_study_key(name: str, value: Any, key: str, source: str | None) -> None:
    if name in _SET_BY_STUDY:
        raise SpecError(key, f"{name!r} is set by the study (study.step_sizes / optimizers / parameterisations)", source)
    if name == "policy_kwargs" and isinstance(value, Mapping) and "optimizer_class" in value:
        raise SpecError(key + ".optimizer_class", "set by the study (study.optimizers)", source)


def expand_study(sweep: SweepSpec, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> list[RunSpec]:
    """
    One :class:`RunSpec` per algorithm x parameterisation x optimiser x step size x seed (that nesting order), each
    with the study's stopping rule; hyperparameters: file entry < spec ``hyperparams`` < ``overrides`` < the study's.

    :param sweep: A validated spec of kind ``stepsize_study``
    :param overrides: Command-line overrides (may not touch what the study sets)
    :return: The runs; ids are unique
    :raises SpecError: If a resolved configuration is invalid
    """
    study = sweep.study
    version = integration.package_version()
    stopping = {key: study[key] for key in ("threshold", "n_episodes", "max_iterations")}
    runs: list[RunSpec] = []
    for algo, entry in sweep.algorithms.items():
        extra = dict((overrides or {}).get(algo, {}))
        for name, value in extra.items():
            _check_not_study_key(name, value, f"--set {algo}.{name}", None)
        # REINFORCE-style algorithms take the optimiser as optimizer="sgd"|...; SB3's through policy_kwargs
        by_name = "optimizer" in config.algorithm_keys(entry["class"])
        for parameterisation in study["parameterisations"]:
            env_id = study["envs"][parameterisation]
            base, source = integration.load_entry(algo, entry["class"], env_id, entry["hyperparams_file"])
            for optimizer in study["optimizers"]:
                for learning_rate in study["learning_rates"]:
                    hyperparams = copy.deepcopy({**base, **entry["hyperparams"], **extra})
                    hyperparams["policy"] = PARAMETERISATIONS[parameterisation]["policy"]
                    hyperparams["learning_rate"] = learning_rate
                    if by_name:
                        hyperparams["optimizer"] = optimizer
                        if optimizer == "rmsprop":  # written out, so that the run's hash says which RMSprop it ran
                            hyperparams["optimizer_kwargs"] = study_rmsprop_kwargs(hyperparams.get("optimizer_kwargs"))
                    else:
                        policy_kwargs = hyperparams.get("policy_kwargs") or {}
                        hyperparams["policy_kwargs"] = {**policy_kwargs, "optimizer_class": OPTIMIZERS[optimizer]}
                        if optimizer == "rmsprop":  # the study's beta 0.05, as REINFORCE's default (not torch's 0.01)
                            kwargs = study_rmsprop_kwargs(policy_kwargs.get("optimizer_kwargs"))
                            hyperparams["policy_kwargs"]["optimizer_kwargs"] = kwargs
                    hyperparams["n_timesteps"] = sweep.n_timesteps[env_id]
                    point = {"learning_rate": learning_rate, "optimizer": optimizer, "parameterisation": parameterisation}
                    runs += configuration_runs(
                        sweep, algo, env_id, hyperparams, point, source, version, diagnostics=True, stopping=stopping
                    )
    assert len({run.run_id for run in runs}) == len(runs), "run ids must be unique"
    return runs


def study_plan_lines(sweep: SweepSpec, runs: Sequence[RunSpec]) -> list[str]:
    """
    :param sweep: A spec of kind ``stepsize_study``
    :param runs: Its runs
    :return: The dry run's lines about the study (its product, the drawn step sizes, the stopping rule)
    """
    study = sweep.study
    steps = study["step_sizes"]
    cap = f"{study['max_iterations']} iterations" if study["max_iterations"] else "no iteration cap"
    return [
        f"  step-size study: {len(sweep.algorithms)} algorithms {list(sweep.algorithms)} x {len(study['optimizers'])} "
        f"optimisers {study['optimizers']} x {len(study['parameterisations'])} parameterisations "
        f"{study['parameterisations']} x {steps['n']} step sizes x {len(sweep.seeds)} seeds {sweep.seeds} = {len(runs)} runs",
        f"  step sizes, log-uniform in [{steps['low']:g}, {steps['high']:g}] (seed {study['seed']}): "
        + ", ".join(f"{value:.4g}" for value in study["learning_rates"]),
        f"  envs: {study['envs']}",
        f"  each run stops when mean - 3 sd / sqrt(n) of its last n = {study['n_episodes']} training returns >= "
        f"{study['threshold']:g}, else at {cap} or the timestep cap below; the cost below assumes every run "
        "reaches the timestep cap (an upper bound)",
    ]
