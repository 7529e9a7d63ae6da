"""
What a bad spec is told: pydantic errors of the spec models as :class:`SpecError` messages (key, bad value, what is
allowed, the YAML 1.1 hint, "did you mean"), the checks that need more than a type, and the key table of
``sb3-ppodice sweep schema``, all read from the models.
"""

from __future__ import annotations

import difflib
import json
import re
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, TypeAdapter, ValidationError
from pydantic.fields import FieldInfo

from sb3_ppodice.experiments import integration
from sb3_ppodice.experiments.spec import Count, SpecError, SweepFile

__all__ = [
    "allowed_keys",
    "as_mapping",
    "check_env",
    "check_keys",
    "did_you_mean",
    "positive_int",
    "schema_rows",
    "spec_key",
    "string_hint",
    "validation_error",
]


def did_you_mean(word: str, options: Sequence[str]) -> str:
    """:return: `` (did you mean 'option'?)`` for the closest of ``options``, or ``""``"""
    close = difflib.get_close_matches(word, options, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _unwrap(annotation: Any) -> tuple[Any, list[Any], bool]:
    """``Annotated[X | None, ...]`` -> ``(X, constraints, whether None, YAML null, is allowed)``."""
    metadata: list[Any] = []
    optional = False
    while True:
        if typing.get_origin(annotation) is Annotated:
            annotation, *extra = typing.get_args(annotation)
            for item in extra:  # constraints, or a FieldInfo holding them
                metadata.extend(item.metadata if isinstance(item, FieldInfo) else [item])
        elif typing.get_origin(annotation) in (typing.Union, types.UnionType):
            members = [arg for arg in typing.get_args(annotation) if arg is not type(None)]
            optional = optional or len(members) < len(typing.get_args(annotation))
            if len(members) != 1:
                return annotation, metadata, optional
            annotation = members[0]
        else:
            return annotation, metadata, optional


def _field_at(loc: Sequence[str | int], model: type[BaseModel] = SweepFile) -> tuple[Any, list[Any], str, bool]:
    """The annotation, constraints, description and nullability of the key at ``loc`` (a pydantic error location)."""
    annotation: Any = model
    metadata: list[Any] = []
    description = ""
    for part in loc:
        annotation = _unwrap(annotation)[0]
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            field = next((f for n, f in annotation.model_fields.items() if part in (n, f.alias)), None)
            if field is None:
                return Any, [], "", False
            annotation, metadata, description = field.annotation, list(field.metadata), field.description or ""
        elif typing.get_origin(annotation) in (dict, list):
            annotation, metadata = typing.get_args(annotation)[-1], []
        else:
            return Any, [], description, False
    annotation, more, optional = _unwrap(annotation)
    return annotation, metadata + more, description, optional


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
    article = "a non-empty" if "MinLen" in bounds else "a"
    if typing.get_origin(annotation) is list:
        inner, inner_metadata, _ = _unwrap(typing.get_args(annotation)[0])
        if typing.get_origin(inner) is Literal:
            return f"{article} list of {list(typing.get_args(inner))}"
        return f"{article} list" + ("" if inner is Any else f" ({_expected(inner, inner_metadata)} each)")
    if typing.get_origin(annotation) is dict or (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
        return f"{article} mapping"
    if annotation is str:
        return f"{article} string"
    return {bool: "true or false"}.get(annotation, "a value of another type")


def allowed_keys(loc: Sequence[str | int], model: type[BaseModel] = SweepFile) -> list[str]:
    """:return: The keys allowed in the block at ``loc`` of ``model`` (``()``: its top level), sorted"""
    annotation = _field_at(loc, model)[0]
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
    The first problem of a pydantic validation as a :class:`SpecError`.

    :param error: From validating ``model``
    :param source: The spec file
    :param model: The validated model
    :param prefix: Its location in the spec (``("study",)``)
    :return: The error to raise
    """
    first = error.errors()[0]
    loc, value, kind = tuple(first["loc"]), first["input"], first["type"]
    key = spec_key((*prefix, *loc))
    if loc and loc[-1] == "[key]":  # a mapping's key: outside its Literal, or not a string
        key = ".".join([spec_key((*prefix, *loc[:-2])), str(loc[-2])])
        key_type = typing.get_args(_field_at(loc[:-2], model)[0])[0]
        if typing.get_origin(key_type) is not Literal:
            return SpecError(key, f"the key {value!r} is not a string (quote it in the YAML)", source)
        allowed = [str(arg) for arg in typing.get_args(key_type)]
        return SpecError(key, f"unknown key{did_you_mean(str(value), allowed)}; allowed: {allowed}", source)
    if kind == "extra_forbidden":
        allowed = allowed_keys(loc[:-1], model)
        return SpecError(key, f"unknown key{did_you_mean(str(loc[-1]), allowed)}; allowed: {allowed}", source)
    annotation, metadata, description, optional = _field_at(loc, model)
    if kind == "missing":
        return SpecError(key, f"missing; expected {description}", source)
    if kind == "string_pattern_mismatch":
        return SpecError(key, f"{value!r}: expected {description}", source)
    expected = _expected(annotation, metadata) + (" or null" if optional else "")
    if kind == "too_short":
        return SpecError(key, f"{value!r}: expected {expected}" + (f": {description}" if description else ""), source)
    hint = string_hint(value)
    if typing.get_origin(annotation) is Literal and isinstance(value, str):
        hint = did_you_mean(value, [str(arg) for arg in typing.get_args(annotation)])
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
        annotation, metadata, _ = _unwrap(info.annotation)
        inner = _unwrap(typing.get_args(annotation)[-1] if typing.get_origin(annotation) is dict else annotation)[0]
        expected = "see the description" if annotation is Any else _expected(annotation, [*info.metadata, *metadata])
        if info.is_required():
            default = "required"
        elif info.default_factory is not None:  # a nested block: its own keys follow with their defaults
            default = "see below"
        else:
            default = json.dumps(info.default)
        rows.append((key, expected, default, info.description or ""))
        if isinstance(inner, type) and issubclass(inner, BaseModel):
            rows.extend(schema_rows(inner, key + (".<name>." if inner is not annotation else ".")))
    return rows


def string_hint(value: Any) -> str:
    """:return: The YAML 1.1 hint for a number read as a string (``3e-4``), or ``""``"""
    if isinstance(value, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", value.strip()):
        return (
            f" (YAML 1.1 reads {value} as a string: write it with a dot and a signed exponent, e.g. 3.0e-4, "
            f"or !!float {value})"
        )
    return ""


_COUNT: TypeAdapter[int] = TypeAdapter(Count, config=ConfigDict(strict=True))


def positive_int(value: Any, key: str, source: str | None) -> int:
    """:return: ``value``, a :data:`~sb3_ppodice.experiments.spec.Count`, as an int; else raises :class:`SpecError`"""
    try:
        return _COUNT.validate_python(value)
    except ValidationError:
        raise SpecError(key, f"{value!r} is not a positive integer{string_hint(value)}", source) from None


def check_keys(data: Mapping[str, Any], allowed: Sequence[str], where: str, source: str | None) -> None:
    """Raise :class:`SpecError` on the first key of ``data`` not in ``allowed`` (``where``: the key's prefix)."""
    for key in data:
        if key not in allowed:
            hint = did_you_mean(str(key), allowed)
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
        hint = integration.atari_hint(env_id)
        raise SpecError(key, f"unknown env {env_id!r}; close registered ids: {close or 'none'}{hint}", source)
    problem = integration.missing_env_dependency(env_id)
    if problem:
        raise SpecError(key, problem, source)
    return env_id
