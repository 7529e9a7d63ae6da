"""
Sweep specs as data: the spec file's typed models (:class:`SweepFile` and its blocks: pydantic, strict types, no
unknown keys) with their error messages, the validated :class:`SweepSpec`, the frozen :class:`RunSpec` and its
hash. Parsing and expansion are in :mod:`sb3_ppodice.experiments.plan`.

A sweep spec names algorithms, envs, a grid of hyperparameters per algorithm, explicit seeds, the training
length, the evaluation protocol and the diagnostics switch. Each run has a deterministic id
``algo/env/hash/seed_N``: the hash covers the fully resolved configuration and the package version, so a resume
never reuses a stale result. Everything here is pure (no folders, no argv).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
from collections.abc import Mapping, Sequence
import types
import typing
from dataclasses import asdict, dataclass, field
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError
from pydantic.fields import FieldInfo

from sb3_ppodice.experiments import integration, kinds

__all__ = [
    "KINDS",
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
    "allowed_keys",
    "as_mapping",
    "check_env",
    "check_keys",
    "config_hash",
    "is_int",
    "is_number",
    "positive_int",
    "safe_name",
    "schema_rows",
    "spec_key",
    "string_hint",
    "validation_error",
    "whole_number",
]

#: Spec kinds: a plain grid sweep, or the step-size study (:mod:`sb3_ppodice.experiments.stepsize.study`).
KINDS = ("sweep", *kinds.STUDY_KINDS)
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(text: str) -> str:
    """:return: ``text`` with every run of characters other than letters, digits, '.', '_' and '-' replaced by '_'"""
    return _UNSAFE.sub("_", text)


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


# --------------------------------------------------------------------------------------------------------------------
# The spec file, typed: pydantic models with strict types and no unknown keys (a string "3e-4" stays a string)


def whole_number(value: Any) -> Any:
    """``1.0e6`` (a whole-number float, as YAML writes large counts) -> ``1000000``; anything else unchanged."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


#: A positive integer, also written as a whole-number float (``1.0e6``)
Count = Annotated[int, BeforeValidator(whole_number), Field(gt=0)]
_Seed = Annotated[int, Field(ge=0)]


class Block(BaseModel):
    """A block of a spec file: strict types (nothing coerced), no unknown keys, frozen."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, populate_by_name=True)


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
    seed: _Seed = Field(0, description="seed of the resampling (numpy Generator)")


class SweepFile(Block):
    """A sweep spec file (``yaml.safe_load``-ed); the fields are its top-level keys."""

    kind: str = Field("sweep", description=f"sweep (algorithms x envs x grid x seeds) or a study: {list(kinds.STUDY_KINDS)}")
    study: dict[str, Any] | None = Field(None, description="the study block of a study kind (see its docs)")
    name: str | None = Field(None, description="a short name: letters, digits, '.', '_', '-' (default: the file's stem)")
    envs: Annotated[list[str], Field(min_length=1)] = Field(description="a non-empty list of gymnasium env ids")
    seeds: Annotated[list[_Seed], Field(min_length=1)] = Field(description="a non-empty list of distinct integers >= 0")
    n_timesteps: Any = Field(description="training length: a positive integer, or a mapping env id -> positive integer")
    evaluation: EvaluationBlock | None = Field(None, description="the evaluation protocol")
    diagnostics: bool = Field(False, description="attach the policy diagnostics callback")
    algorithms: Annotated[dict[str, AlgorithmBlock | None], Field(min_length=1)] = Field(
        description="algorithm name (a zoo name, or any name with 'class') -> its entry"
    )
    thresholds: dict[str, Annotated[float, Field(allow_inf_nan=False)]] | None = Field(
        None, description="env id -> return for time-to-threshold (default: the built-in table)"
    )
    comparisons: ComparisonsBlock | None = Field(None, description="the pre-declared comparisons")
    bootstrap: BootstrapBlock | None = Field(None, description="bootstrap settings")
    description: str = Field("", description="free text")


def _unwrap(annotation: Any) -> tuple[Any, list[Any]]:
    """``Annotated[X | None, ...]`` -> ``(X, metadata)``."""
    metadata: list[Any] = []
    while True:
        if typing.get_origin(annotation) is Annotated:
            annotation, *extra = typing.get_args(annotation)
            for item in extra:  # constraints, or a FieldInfo holding them
                metadata.extend(item.metadata if isinstance(item, FieldInfo) else [item])
        elif typing.get_origin(annotation) in (typing.Union, types.UnionType):
            members = [arg for arg in typing.get_args(annotation) if arg is not type(None)]
            if len(members) != 1:
                return annotation, metadata
            annotation = members[0]
        else:
            return annotation, metadata


def _field_at(loc: Sequence[str | int], model: type[BaseModel] = SweepFile) -> tuple[Any, list[Any], str]:
    """The annotation, constraints and description of the key at ``loc`` (a pydantic error location) in ``model``."""
    annotation: Any = model
    metadata: list[Any] = []
    description = ""
    for part in loc:
        annotation, _ = _unwrap(annotation)
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            field = next((f for n, f in annotation.model_fields.items() if part in (n, f.alias)), None)
            if field is None:
                return Any, [], ""
            annotation, metadata, description = field.annotation, list(field.metadata), field.description or ""
        elif typing.get_origin(annotation) in (dict, list):
            annotation, metadata = typing.get_args(annotation)[-1], []
        else:
            return Any, [], description
    annotation, more = _unwrap(annotation)
    return annotation, metadata + more, description


def _expected(annotation: Any, metadata: Sequence[Any]) -> str:
    """What a value at a key should be, in words."""
    bounds = {type(item).__name__: item for item in metadata}
    number = {int: "an integer", float: "a finite number"}.get(annotation)
    if number is not None:
        low = bounds["Gt"].gt if "Gt" in bounds else bounds["Ge"].ge if "Ge" in bounds else None
        if low == 0:
            return f"a {'positive' if 'Gt' in bounds else 'non-negative'} {number.split(' ', 1)[1]}"
        return number if low is None else f"{number} {'>' if 'Gt' in bounds else '>='} {low}"
    if typing.get_origin(annotation) is Literal:
        return f"one of {list(typing.get_args(annotation))}"
    if typing.get_origin(annotation) is list:
        return "a non-empty list" if "MinLen" in bounds else "a list"
    if typing.get_origin(annotation) is dict or (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
        return "a non-empty mapping" if "MinLen" in bounds else "a mapping"
    if annotation is str and "MinLen" in bounds:
        return "a non-empty string"
    return {bool: "true or false", str: "a string"}.get(annotation, "a value of another type")


def allowed_keys(loc: Sequence[str | int], model: type[BaseModel] = SweepFile) -> list[str]:
    """:return: The keys allowed in the block at ``loc`` of ``model`` (``()``: its top level), sorted"""
    annotation, _, _ = _field_at(loc, model)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return sorted(field.alias or name for name, field in annotation.model_fields.items())
    return []


def spec_key(loc: Sequence[str | int]) -> str:
    """``("seeds", 1)`` -> ``"seeds[1]"``, ``("evaluation", "freq")`` -> ``"evaluation.freq"``."""
    key = ""
    for part in loc:
        key += f"[{part}]" if isinstance(part, int) else (f".{part}" if key else str(part))
    return key or "<top level>"


def validation_error(
    error: ValidationError, source: str | None, model: type[BaseModel] = SweepFile, prefix: Sequence[str | int] = ()
) -> SpecError:
    """
    The first problem of a pydantic validation as a :class:`SpecError`: the dotted key, the bad value, what is
    allowed, the YAML 1.1 hint for numbers read as strings, and "did you mean" for unknown keys and names.

    :param error: From validating ``model``
    :param source: The spec file
    :param model: The validated model
    :param prefix: Its location in the spec (``("study",)``)
    :return: The error to raise
    """
    first = error.errors()[0]
    loc, value, kind = tuple(first["loc"]), first["input"], first["type"]
    key = spec_key((*prefix, *loc))
    if loc and loc[-1] == "[key]":  # a mapping's key outside its Literal: an unknown key, like an extra one
        key = spec_key((*prefix, *loc[:-1]))
        mapping, _, _ = _field_at(loc[:-2], model)
        allowed = [str(arg) for arg in typing.get_args(typing.get_args(mapping)[0])]
        close = difflib.get_close_matches(str(value), allowed, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return SpecError(key, f"unknown key{hint}; allowed: {allowed}", source)
    if kind == "extra_forbidden":
        allowed = allowed_keys(loc[:-1], model)
        close = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return SpecError(key, f"unknown key{hint}; allowed: {allowed}", source)
    annotation, metadata, description = _field_at(loc, model)
    if kind == "missing":
        return SpecError(key, f"missing; expected {description}", source)
    expected = _expected(annotation, metadata)
    if kind == "too_short":
        return SpecError(key, f"{value!r}: expected {expected}", source)
    hint = string_hint(value)
    if typing.get_origin(annotation) is Literal and isinstance(value, str):
        close = difflib.get_close_matches(value, [str(arg) for arg in typing.get_args(annotation)], n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
    return SpecError(key, f"{value!r} is not {expected}{hint}", source)


def schema_rows(model: type[BaseModel] = SweepFile, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """
    The spec's keys, read from the models (``sb3-ppodice sweep schema``).

    :param model: A spec model
    :param prefix: Its dotted location in the spec
    :return: ``(key, expected value, default, description)`` per key, nested blocks after their key
    """
    rows: list[tuple[str, str, str, str]] = []
    for name, info in model.model_fields.items():
        key = prefix + (info.alias or name)
        annotation, metadata = _unwrap(info.annotation)
        metadata = list(info.metadata) + metadata
        inner = typing.get_args(annotation)[-1] if typing.get_origin(annotation) is dict else annotation
        inner, _ = _unwrap(inner)
        expected = "see the description" if annotation is Any else _expected(annotation, metadata)
        default = "required" if info.is_required() else json.dumps(info.default)
        rows.append((key, expected, default, info.description or ""))
        if isinstance(inner, type) and issubclass(inner, BaseModel):
            rows.extend(schema_rows(inner, key + (".<name>." if inner is not annotation else ".")))
    return rows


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
        return f"{safe_name(self.algo)}/{safe_name(self.env_id)}/{self.config_hash}/seed_{self.seed}"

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
