"""Validating an entry: every key against the algorithm's ``__init__`` signature, the zoo's own keys and PPO's ranges."""

import copy
import difflib
import inspect
import math
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Union

import gymnasium as gym
from stable_baselines3.common.vec_env import VecNormalize

from sb3_ppodice.common.ranges import out_of_range
from sb3_ppodice.experiments.config.errors import ConfigError
from sb3_ppodice.experiments.config.registry import algorithm_name, get_algorithm_class, resolve_dotted_name
from sb3_ppodice.experiments.config.schedules import LIN_RE

# Keys rl-zoo3 consumes itself (never passed to the constructor, except ``policy`` and ``policy_kwargs``),
# with the types we accept for them. The zoo ``eval``s ``policy_kwargs``, ``normalize`` and ``monitor_kwargs``
# when they are strings: we accept mappings only (no code in config).
_WrapperSpec = Union[str, list[Union[str, dict[str, Union[dict[str, Any], None]]]], None]  # noqa: UP007


ZOO_KEYS: dict[str, Any] = {
    "n_timesteps": float,  # an int, or a float such as !!float 1e6 (the zoo applies int())
    "n_envs": int,
    "normalize": Union[bool, dict[str, Any]],  # noqa: UP007
    "policy": str,
    "policy_kwargs": dict[str, Any],
    "env_wrapper": _WrapperSpec,
    "vec_env_wrapper": _WrapperSpec,
    "callback": _WrapperSpec,
    "frame_stack": int,
    "env_kwargs": dict[str, Any],
    "noise_type": str,
    "noise_std": float,
    "monitor_kwargs": dict[str, Any],
}


# The only keys whose ``lin_<value>`` strings rl-zoo3 turns into schedules itself.
ZOO_SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf", "delta_std")


# Constructor arguments rl-zoo3 sets from its command line: a YAML value would clash with them.
_SET_BY_ZOO = ("env", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model")


# Policy constructor arguments the algorithm passes itself.
_SET_BY_ALGORITHM = ("observation_space", "action_space", "lr_schedule", "use_sde")


_NOISE_TYPES = ("normal", "ornstein-uhlenbeck")


def _constructor_types(cls: type, exclude: tuple[str, ...]) -> dict[str, Any]:
    """
    Parameter name -> annotation (``Any`` where absent) of ``cls.__init__``, without its first parameter (the
    instance, ``self``), ``exclude``, ``*args`` and ``**kwargs``.
    """
    init = cls.__init__  # type: ignore[misc]
    try:
        hints = typing.get_type_hints(init)
    except Exception:  # one unresolvable forward reference: resolve the parameters one by one
        hints = {}
        for name, annotation in getattr(init, "__annotations__", {}).items():
            try:
                hints[name] = typing.get_type_hints(_Annotated(annotation), getattr(init, "__globals__", None))["x"]
            except Exception:
                continue
    allowed = {}
    for name, parameter in list(inspect.signature(init).parameters.items())[1:]:
        if name in exclude or parameter.kind in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD):
            continue
        allowed[name] = hints.get(name, Any)
    return allowed


def policy_kwarg_keys(policy_class: type) -> dict[str, Any]:
    """
    The ``policy_kwargs`` keys a policy class accepts: its constructor's parameters and, when it forwards
    ``**kwargs`` (e.g. ``SquashedGaussianActorCriticPolicy``), those of the base classes it forwards them to.

    :param policy_class: The policy class
    :return: Key -> expected type
    """
    allowed: dict[str, Any] = {}
    for cls in policy_class.__mro__:
        if cls is object or "__init__" not in vars(cls):
            continue
        for name, annotation in _constructor_types(cls, _SET_BY_ALGORITHM).items():
            allowed.setdefault(name, annotation)
        parameters = inspect.signature(cls.__init__).parameters.values()  # type: ignore[misc]
        if not any(parameter.kind is parameter.VAR_KEYWORD for parameter in parameters):
            break
    return allowed


class _Annotated:
    """A stand-in object with a single annotation ``x``, to resolve one annotation with ``typing.get_type_hints``."""

    def __init__(self, annotation: Any) -> None:
        self.__annotations__ = {"x": annotation}


def algorithm_keys(algo: str | type) -> dict[str, Any]:
    """
    The keys an entry may hold for ``algo``: the constructor's parameters (from its ``__init__`` signature, less
    those the zoo sets from its command line) and the keys the zoo consumes itself.

    :param algo: Algorithm name, dotted class name or class
    :return: Key -> expected type
    """
    keys = _constructor_types(get_algorithm_class(algo), _SET_BY_ZOO)
    keys.update(ZOO_KEYS)
    return keys


def _union_args(annotation: Any) -> tuple[Any, ...]:
    if typing.get_origin(annotation) in (Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def _accepts_number(annotation: Any) -> bool:
    return any(arg in (float, int) for arg in _union_args(annotation))


def is_schedule(annotation: Any) -> bool:
    return any(typing.get_origin(arg) is Callable or arg is Callable for arg in _union_args(annotation))


def class_bounds(annotation: Any) -> list[type]:
    """The ``X`` of each ``type[X]`` in the annotation."""
    bounds = []
    for arg in _union_args(annotation):
        if typing.get_origin(arg) is type:
            inner = typing.get_args(arg)
            bounds.append(inner[0] if inner and isinstance(inner[0], type) else object)
    return bounds


def _matches(value: Any, annotation: Any) -> bool:  # noqa: C901
    """Whether a plain YAML value fits ``annotation`` (classes are accepted as dotted-name strings)."""
    if annotation is Any or annotation is inspect.Parameter.empty:
        return True
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (Union, types.UnionType):
        return any(_matches(value, arg) for arg in args)
    if annotation is type(None) or annotation is None:
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if annotation is str:
        return isinstance(value, str)
    if origin is type:
        return isinstance(value, str) or isinstance(value, type)
    if origin is Callable or annotation is Callable:
        return False  # only schedules, handled by the caller
    if origin in (list, tuple) or annotation in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(_matches(v, a) for v, a in zip(value, args, strict=True))
        return not args or all(_matches(v, args[0]) for v in value)
    if origin is dict or annotation is dict:
        if not isinstance(value, dict):
            return False
        return len(args) != 2 or all(_matches(k, args[0]) and _matches(v, args[1]) for k, v in value.items())
    if isinstance(annotation, type):
        return isinstance(value, annotation)
    return True


def _describe(annotation: Any) -> str:
    if annotation is type(None):
        return "null"
    if isinstance(annotation, type) and typing.get_origin(annotation) is None:
        return annotation.__name__
    if typing.get_origin(annotation) is type:
        return "a dotted class name"
    if typing.get_origin(annotation) in (Union, types.UnionType):
        return " or ".join(_describe(arg) for arg in typing.get_args(annotation))
    return str(annotation).replace("typing.", "")


def _looks_numeric(value: str) -> bool:
    try:
        float(value)
    except ValueError:
        return False
    return True


def _check_value(key: str, value: Any, annotation: Any, schedulable: bool, where: dict[str, Any]) -> None:
    """Raise :class:`ConfigError` if ``value`` does not fit ``annotation``."""
    if isinstance(value, str) and _accepts_number(annotation) and _looks_numeric(value):
        raise ConfigError(
            f"{value!r} is read by YAML as a string, not a number: write it with a dot and a signed exponent "
            f"(e.g. 3.0e-4) or as !!float {value}",
            key=key,
            **where,
        )
    if schedulable and isinstance(value, str):
        match = LIN_RE.match(value)
        if match is None or not _looks_numeric(match["value"]):
            raise ConfigError(f"{value!r} is neither a number nor a linear schedule 'lin_<initial value>'", key=key, **where)
        return
    if not _matches(value, annotation):
        hint = ""
        if isinstance(value, str) and key in ("policy_kwargs", "normalize", "monitor_kwargs"):
            hint = ": write a YAML mapping, not Python code in a string"
        elif is_schedule(annotation) or typing.get_origin(annotation) is Callable:
            hint = ": a schedule is written 'lin_<initial value>'"
        elif isinstance(annotation, type) and not isinstance(value, annotation) and key == "action_noise":
            hint = ": use noise_type and noise_std"
        raise ConfigError(f"expected {_describe(annotation)}, got {value!r} ({type(value).__name__}){hint}", key=key, **where)


def resolve_class(key: str, value: Any, bounds: list[type], where: dict[str, Any]) -> Any:
    if not isinstance(value, str):
        return value
    try:
        obj = resolve_dotted_name(value)
    except ImportError as e:
        raise ConfigError(str(e), key=key, **where) from e
    if not isinstance(obj, type) or not any(issubclass(obj, bound) for bound in bounds):
        expected = " or ".join(f"{bound.__module__}.{bound.__qualname__}" for bound in bounds)
        raise ConfigError(f"{value!r} is not a subclass of {expected}", key=key, **where)
    return obj


def resolve_policy_class(algo: str | type, policy: Any, where: dict[str, Any]) -> type:
    algo_class = get_algorithm_class(algo)
    if isinstance(policy, str) and policy in algo_class.policy_aliases:
        return algo_class.policy_aliases[policy]
    if isinstance(policy, str) and "." in policy:
        return resolve_class("policy", policy, [object], where)
    if isinstance(policy, type):
        return policy
    raise ConfigError(
        f"unknown policy {policy!r}: use one of {sorted(algo_class.policy_aliases)} or a dotted name", key="policy", **where
    )


def _check_mapping_keys(key: str, value: dict[str, Any], allowed: dict[str, Any], what: str, where: dict[str, Any]) -> None:
    for sub_key, sub_value in value.items():
        dotted = f"{key}.{sub_key}"
        if sub_key not in allowed:
            raise ConfigError(f"unknown key for {what} (known: {', '.join(sorted(allowed))})", key=dotted, **where)
        _check_value(dotted, sub_value, allowed[sub_key], False, where)
        bounds = class_bounds(allowed[sub_key])
        if bounds and isinstance(sub_value, str):
            resolve_class(dotted, sub_value, bounds, where)


def _wrapper_bases() -> dict[str, tuple[type, str]]:
    """What each of the zoo's wrapper/callback keys may name: the base class and how rl-zoo3 calls it."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnvWrapper

    return {
        "env_wrapper": (gym.Wrapper, "wrapper_class(env, **kwargs)"),
        "vec_env_wrapper": (VecEnvWrapper, "wrapper_class(vec_env, **kwargs)"),
        "callback": (BaseCallback, "callback_class(**kwargs)"),
    }


def _check_wrapper_kwargs(key: str, name: str, cls: type, kwargs: dict[str, Any], where: dict[str, Any]) -> None:
    """Check a wrapper's or callback's YAML kwargs against its ``__init__`` (names, and that none is missing)."""
    parameters = list(inspect.signature(cls.__init__).parameters.values())[1:]  # type: ignore[misc]  # without self
    if key != "callback" and parameters and parameters[0].kind != parameters[0].VAR_POSITIONAL:
        passed = parameters.pop(0)  # rl-zoo3 passes the env (or the VecEnv) positionally
        if passed.name in kwargs:
            raise ConfigError(f"{name}: {passed.name!r} is passed by rl-zoo3 (the env), not in the file", key=key, **where)
    named = [p for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    names = [p.name for p in named]
    takes_any = any(p.kind == p.VAR_KEYWORD for p in parameters)
    unknown = [sub_key for sub_key in kwargs if sub_key not in names]
    if unknown and not takes_any:
        raise ConfigError(
            f"{name} has no argument {', '.join(map(repr, unknown))} (its arguments: {', '.join(names) or 'none'})",
            key=key,
            **where,
        )
    missing = [p.name for p in named if p.default is p.empty and p.name not in kwargs]
    if missing:
        raise ConfigError(f"{name} needs the argument(s) {', '.join(map(repr, missing))}", key=key, **where)


def _check_wrappers(key: str, value: Any, where: dict[str, Any]) -> None:
    """
    ``env_wrapper``, ``vec_env_wrapper`` and ``callback``: rl-zoo3 imports each dotted name and calls it with the
    YAML kwargs, so each must name a class of the right kind (a ``gymnasium.Wrapper``, an SB3 ``VecEnvWrapper``,
    an SB3 ``BaseCallback``), not any importable callable, and its kwargs must fit the class's ``__init__``.
    """
    base, call = _wrapper_bases()[key]
    allowed = f"a subclass of {base.__module__}.{base.__qualname__} (rl-zoo3 calls {call})"
    items = value if isinstance(value, list) else [] if value is None else [value]
    for item in items:
        kwargs: dict[str, Any] = {}
        if isinstance(item, dict):
            if len(item) != 1:
                raise ConfigError("each wrapper/callback with arguments is a one-key mapping name: {kwargs}", key=key, **where)
            item, kwargs = next(iter(item.items()))
            kwargs = kwargs or {}
        if not isinstance(item, str):
            raise ConfigError(f"expected a dotted class name, got {item!r}: {key} takes {allowed}", key=key, **where)
        try:
            obj = resolve_dotted_name(item)
        except ImportError as e:
            raise ConfigError(f"{e}; {key} takes {allowed}", key=key, **where) from e
        if not (isinstance(obj, type) and issubclass(obj, base)):
            raise ConfigError(f"{item!r} is not allowed: {key} takes {allowed}", key=key, **where)
        _check_wrapper_kwargs(key, item, obj, kwargs, where)


def _check_key(algo: str | type, allowed: dict[str, Any], key: str, value: Any, where: dict[str, Any]) -> None:
    """Check one top-level key of an entry: known, of the right type, its dotted name importable."""
    if key in _SET_BY_ZOO:
        raise ConfigError("is set from the command line (--seed, --device, --verbose, -tb), not in the file", key=key, **where)
    if key not in allowed:
        close = difflib.get_close_matches(key, list(allowed), n=2)
        hint = f"did you mean {' or '.join(map(repr, close))}? " if close else ""
        raise ConfigError(
            f"unknown key for {algorithm_name(algo)} ({hint}known: {', '.join(sorted(allowed))})", key=key, **where
        )
    annotation = allowed[key]
    if key in ZOO_SCHEDULE_KEYS and value is None:
        raise ConfigError("null is rejected by rl-zoo3's schedule parsing: omit the key instead", key=key, **where)
    _check_value(key, value, annotation, is_schedule(annotation), where)
    bounds = class_bounds(annotation)
    if bounds and isinstance(value, str):
        resolve_class(key, value, bounds, where)


def validate_entry(
    algo: str | type,
    entry: Mapping[str, Any],
    *,
    path: str | Path | None = None,
    env: str | None = None,
    required: tuple[str, ...] = (),
) -> dict[str, Any]:
    """
    Check one entry for ``algo``: known keys, value types, dotted names importable, schedule strings well formed.

    :param algo: Algorithm name, dotted class name or class
    :param entry: The raw entry (as read by YAML)
    :param path: The file, for error messages
    :param env: The entry's name, for error messages
    :param required: Keys that must be present (file entries need :data:`REQUIRED_KEYS`: the zoo reads both;
        a harness merging an entry with its own budget may require none)
    :return: A deep copy of the entry (still raw)
    """
    where: dict[str, Any] = {"path": path, "env": env}
    for key in required:
        if key not in entry:
            raise ConfigError(f"missing (an entry needs {', '.join(map(repr, required))})", key=key, **where)
    for key, value in entry.items():
        check_value(algo, key, value, path=path, env=env)
    policy_class = resolve_policy_class(algo, entry.get("policy", "MlpPolicy"), where)
    if "policy_kwargs" in entry:
        policy_keys = policy_kwarg_keys(policy_class)
        _check_mapping_keys("policy_kwargs", entry["policy_kwargs"], policy_keys, policy_class.__name__, where)
    if "noise_type" in entry and "noise_std" not in entry:
        raise ConfigError("noise_type needs noise_std", key="noise_std", **where)
    return copy.deepcopy(dict(entry))


def _is_ppo_family(algo: str | type) -> bool:
    """Whether ``algo`` is PPO or a subclass (its tighter ranges apply); False when it cannot be resolved here."""
    from stable_baselines3 import PPO

    try:
        cls = get_algorithm_class(algo)
    except (ValueError, ImportError, AttributeError, KeyError):
        return False
    return isinstance(cls, type) and issubclass(cls, PPO)


def check_value(algo: str | type, key: str, value: Any, *, path: str | Path | None = None, env: str | None = None) -> None:
    """
    Check one key of an entry on its own: known for ``algo``, of the right type, its dotted names importable, its
    schedule string well formed. What depends on other keys (``policy_kwargs`` against the entry's policy,
    ``noise_std`` next to ``noise_type``) is left to :func:`validate_entry`.

    :param algo: Algorithm name, dotted class name or class
    :param key: The key
    :param value: Its raw value (as read by YAML)
    :param path: The file, for error messages
    :param env: The entry's name, for error messages
    :raises ConfigError: Naming the key, the value and what is allowed
    """
    where: dict[str, Any] = {"path": path, "env": env}
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{value!r} is not a finite number", key=key, **where)
    _check_key(algo, algorithm_keys(algo), key, value, where)
    problem = out_of_range(key, value, ppo_family=_is_ppo_family(algo))
    if problem is not None:
        raise ConfigError(f"{value!r} {problem}", key=key, **where)
    if key == "n_timesteps" and isinstance(value, float) and not value.is_integer():
        raise ConfigError(f"{value!r} is not a whole number", key="n_timesteps", **where)
    if key == "normalize" and isinstance(value, dict):
        _check_mapping_keys("normalize", value, _constructor_types(VecNormalize, ("venv",)), "VecNormalize", where)
    if key in ("env_wrapper", "vec_env_wrapper", "callback"):
        _check_wrappers(key, value, where)
    if key == "noise_type" and value not in _NOISE_TYPES:
        raise ConfigError(f"{value!r} is not one of {_NOISE_TYPES}", key="noise_type", **where)
