"""
Sweep specs as data (pure): the spec file's typed models (:class:`SweepFile` and its blocks), the validated
:class:`SweepSpec`, and the frozen :class:`RunSpec` with its id ``algo/env/hash/seed_N``, whose hash covers the
resolved configuration and the package version (a resume never reuses a stale result).
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from sb3_ppodice.experiments import integration

__all__ = [
    "AlgorithmBlock",
    "Block",
    "BootstrapBlock",
    "ComparisonsBlock",
    "Count",
    "EvalSpec",
    "EvaluationBlock",
    "RunSpec",
    "SpecError",
    "SweepFile",
    "SweepSpec",
    "config_hash",
    "safe_name",
    "whole_number",
]


def safe_name(text: str) -> str:
    """:return: ``text`` with every run of characters other than letters, digits, '.', '_' and '-' replaced by '_'"""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


class SpecError(ValueError):
    """
    A sweep spec is invalid (raised before any run starts).

    :param key: Dotted path of the offending key (``algorithms.ppo.grid.learning_rate[1]``)
    :param message: What is wrong and what is allowed
    :param source: The spec file, if any
    """

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key = key
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}key {key!r}: {message}")


def only_algorithms(only: Sequence[str], names: Sequence[str]) -> list[str]:
    """
    The algorithms that ``--only`` names (repeatable, comma-separated), in the spec's order.

    :param only: The option's values (``["ppo,ppodice", "td3"]``)
    :param names: The spec's algorithms
    :raises SpecError: When a name is not one of ``names`` (named, with those allowed), or none is given
    """
    wanted = {name.strip() for item in only for name in item.split(",") if name.strip()}
    unknown = sorted(wanted - set(names))
    if unknown or not wanted:
        raise SpecError("--only", f"{', '.join(unknown) or repr('')} is not an algorithm of this spec; allowed: {list(names)}")
    return [name for name in names if name in wanted]


def whole_number(value: Any) -> Any:
    """``1.0e6`` (a whole-number float, as YAML writes large counts) -> ``1000000``; anything else unchanged."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


#: A positive integer, also written as a whole-number float (``1.0e6``)
Count = Annotated[int, BeforeValidator(whole_number), Field(gt=0)]
_Seed = Annotated[int, Field(ge=0)]


class Block(BaseModel):
    """A block of a spec file: strict types (nothing coerced), no unknown keys, frozen."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class EvaluationBlock(Block):
    """``evaluation``: deterministic (by default) evaluation every ``freq`` timesteps for ``n_episodes`` episodes."""

    freq: Count = Field(10_000, description="timesteps between evaluations, counted over all envs")
    n_episodes: Count = Field(10, description="episodes per evaluation")
    deterministic: bool = Field(True, description="use the deterministic action")


class AlgorithmBlock(Block):
    """One entry of ``algorithms``."""

    class_name: str | None = Field(
        None,
        alias="class",
        description="dotted name of a BaseAlgorithm subclass (package.module:Class or package.module.Class); "
        "default: the class of a zoo algorithm name",
    )
    hyperparams_file: Annotated[str, Field(min_length=1)] | None = Field(
        None, description="path of a zoo-format YAML file, relative to the spec (default: the shipped file)"
    )
    hyperparams: dict[str, Any] | None = Field(None, description="fixed hyperparameters applied to every grid point")
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] | None = Field(
        None, description="hyperparameter -> non-empty list of values (the runs are the product)"
    )


class ComparisonsBlock(Block):
    """``comparisons``: the pre-declared comparisons of every algorithm with a baseline."""

    baseline: str | None = Field(None, description="an algorithm of the sweep (default: ppodice if present, else the first)")
    metric: Literal["final_eval_return", "final_train_reward"] = Field("final_eval_return", description="compared metric")


class BootstrapBlock(Block):
    """``bootstrap``: resamples and seed of every confidence interval."""

    n_resamples: Count = Field(2000, description="bootstrap resamples")
    seed: Annotated[int, BeforeValidator(whole_number), Field(ge=0)] = Field(0, description="seed of the resampling")


class ReferenceBlock(Block):
    """``reference``: published values to set beside the sweep's (:mod:`~sb3_ppodice.experiments.reference`)."""

    file: Annotated[str, Field(min_length=1)] = Field(
        description="a CSV file with the columns env,algorithm,mean,se (lines starting with '#' are comments), relative to "
        "the spec; rows of other envs or algorithms are left out, and at least one row must be the sweep's"
    )
    source: Annotated[str, Field(min_length=1)] = Field(description="where the values come from (printed with them)")


class SweepFile(Block):
    """A sweep spec file (``yaml.safe_load``-ed); the fields are its top-level keys."""

    kind: str = Field(
        "sweep",
        description="sweep (algorithms x envs x grid x seeds), or a kind an installed plug-in declares: a study on this "
        "harness or an engine of its own (sb3-ppodice sweep schema --help lists them)",
    )
    study: dict[str, Any] | None = Field(None, description="the study block of a study kind (see its docs)")
    name: str | None = Field(None, description="a short name: letters, digits, '.', '_', '-' (default: the file's stem)")
    envs: Annotated[list[str], Field(min_length=1)] = Field(description="a non-empty list of gymnasium env ids")
    seeds: Annotated[list[_Seed], Field(min_length=1)] = Field(description="a non-empty list of distinct integers >= 0")
    n_timesteps: Any = Field(description="training length: a positive integer, or a mapping env id -> positive integer")
    evaluation: EvaluationBlock | None = Field(None, description="the evaluation protocol")
    diagnostics: bool = Field(False, description="attach the policy diagnostics callback")
    checkpoint_freq: Count | None = Field(
        None,
        description="timesteps between mid-run checkpoints: an interrupted run resumes from its last one instead of "
        "starting over (kind sweep only; not part of the run ids)",
    )
    algorithms: Annotated[dict[str, AlgorithmBlock | None], Field(min_length=1)] = Field(
        description="algorithm name (a zoo name: " + ", ".join(sorted(integration.ALGORITHMS)) + "; or any name with 'class') "
        "-> its entry"
    )
    thresholds: dict[str, Annotated[float, Field(allow_inf_nan=False)]] | None = Field(
        None, description="env id -> return for time-to-threshold (default: the built-in table)"
    )
    comparisons: ComparisonsBlock | None = Field(None, description="the pre-declared comparisons")
    bootstrap: BootstrapBlock | None = Field(None, description="bootstrap settings")
    reference: ReferenceBlock | None = Field(
        None, description="published values that the report sets beside the sweep's final evaluation returns"
    )
    description: str = Field("", description="free text")


@dataclass(frozen=True)
class EvalSpec:
    """
    The evaluation protocol (:class:`EvaluationBlock`, validated).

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
    A validated sweep spec (plain data), from :func:`~sb3_ppodice.experiments.plan.parse_spec`.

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
    :param checkpoint_freq: Timesteps between mid-run checkpoints of every run (0: none)
    :param reference: ``{"source", "file", "values"}`` (:func:`~sb3_ppodice.experiments.reference.load_reference`'s
        rows), else empty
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
    checkpoint_freq: int = 0
    reference: dict[str, Any] = field(default_factory=dict)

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
    :param stopping: A study run's early stop ``{"threshold", "n_episodes", "max_iterations"}``; empty: not hashed
    :param checkpoint_freq: Timesteps between mid-run checkpoints (:mod:`~sb3_ppodice.experiments.checkpoint`), 0: none;
        never hashed (it does not change what an uninterrupted run computes) and left out of :meth:`to_dict` when 0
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
    checkpoint_freq: int = 0

    @property
    def run_id(self) -> str:
        """``algo/env/hash/seed_N``: deterministic; also the run folder relative to the sweep folder."""
        return f"{safe_name(self.algo)}/{safe_name(self.env_id)}/{self.config_hash}/seed_{self.seed}"

    @property
    def config_label(self) -> str:
        """The grid point as ``key=value, ...`` (``defaults`` when the algorithm has no grid)."""
        return ", ".join(f"{key}={value}" for key, value in self.point.items()) or "defaults"

    def to_dict(self) -> dict[str, Any]:
        """:return: Plain data (JSON-serialisable); no ``checkpoint_freq`` when 0 (the files of runs before it existed)"""
        data = asdict(self)
        if not data["checkpoint_freq"]:
            del data["checkpoint_freq"]
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """:return: The run spec of :meth:`to_dict`'s ``data``"""
        return cls(**{**data, "evaluation": EvalSpec(**data["evaluation"])})


#: Dotted names of classes that moved (the study's own REINFORCE and policy), hashed as they were spelt before: a run
#: folder made before the move keeps its id, so its sweep resumes
HASHED_AS: dict[str, str] = {
    "sb3_ppodice.stepsize.reinforce:REINFORCE": "sb3_ppodice.reinforce:REINFORCE",
    "sb3_ppodice.stepsize.policies.SquashedGaussianActorCriticPolicy": (
        "sb3_ppodice.common.policies.SquashedGaussianActorCriticPolicy"
    ),
}


def config_hash(run: Mapping[str, Any]) -> str:
    """
    :param run: A run's fields (``RunSpec.to_dict()``)
    :return: 10 hex digits of the SHA-256 of its canonical JSON, without ``sweep``, ``seed`` and the hash itself
    """
    payload = {key: value for key, value in run.items() if key not in ("sweep", "seed", "config_hash", "checkpoint_freq")}
    if not payload.get("stopping"):
        payload.pop("stopping", None)  # plain sweeps: the same ids as before the field existed
    hyperparams = payload.get("hyperparams")
    if isinstance(hyperparams, Mapping) and hyperparams.get("divergence_estimator") == "joint":
        # PPODICE's default estimate, which runs from before the key existed ran: naming it keeps their id (should
        # the default move, entries that leave the key out change meaning under the same id: name it there first)
        payload["hyperparams"] = {key: value for key, value in hyperparams.items() if key != "divergence_estimator"}
    canonical = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    for now, before in HASHED_AS.items():  # classes that moved keep the ids their runs had
        canonical = canonical.replace(f'"{now}"', f'"{before}"')
    return hashlib.sha256(canonical.encode()).hexdigest()[:10]
