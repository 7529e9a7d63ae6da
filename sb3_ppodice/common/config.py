"""
Zoo-style YAML hyperparameters: loading, validation and resolution.

A hyperparameter file has rl-baselines3-zoo's format and semantics: one file per algorithm, keyed by env id,
with an ``atari`` and a ``default`` block. One entry is *selected* (the exact env id, else ``atari`` for an Atari
env, else ``default``) and never merged with another; inheritance happens only through explicit YAML anchors
(``<<: *anchor``). So a file means the same through :func:`load_hyperparams` and through rl-zoo3.

Unlike the zoo, no Python code is accepted in a file: ``policy_kwargs`` and ``normalize`` are mappings, classes
(activation functions, features extractors, buffer classes) are dotted names such as ``torch.nn.ReLU``, resolved
with :mod:`importlib` by :func:`resolve_hyperparams`, and ``lin_<value>`` strings denote linear schedules.
Files are read with ``yaml.safe_load`` only; every entry is checked against the algorithm's ``__init__``
signature (plus the keys the zoo consumes itself) and an error names the file, the entry and the key.
The keys whose dotted names rl-zoo3 imports and calls itself (``env_wrapper``, ``vec_env_wrapper``, ``callback``)
must name a ``gymnasium.Wrapper``, an SB3 ``VecEnvWrapper`` and an SB3 ``BaseCallback`` subclass respectively,
with kwargs that fit its ``__init__``: never an arbitrary callable.

Public API: :func:`load_hyperparams` (validated, raw), :func:`resolve_hyperparams` (classes and schedules
resolved), :func:`split_hyperparams`, :func:`make_vec_env_from_hyperparams` and :func:`make_model` (build a
model outside the zoo, as the zoo would).
"""

import copy
import difflib
import importlib
import inspect
import math
import re
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Union

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecFrameStack, VecNormalize

from sb3_ppodice.common.ranges import out_of_range

__all__ = [
    "ALGORITHMS",
    "CONF_SETS",
    "REQUIRED_KEYS",
    "ZOO_KEYS",
    "ZOO_SCHEDULE_KEYS",
    "ConfigError",
    "LinearSchedule",
    "ZooSettings",
    "action_noise",
    "algorithm_keys",
    "check_value",
    "get_algorithm_class",
    "hyperparams_path",
    "is_atari",
    "load_hyperparams",
    "make_callbacks",
    "make_model",
    "make_vec_env_from_hyperparams",
    "read_hyperparams_file",
    "resolve_dotted_name",
    "resolve_hyperparams",
    "select_entry",
    "shipped_files",
    "split_hyperparams",
    "validate_entry",
]

#: Algorithm names (as on the zoo's ``--algo``) and where their classes live.
ALGORITHMS: dict[str, str] = {
    "ppodice": "sb3_ppodice.ppodice:PPODICE",
    "ppo": "stable_baselines3:PPO",
    "a2c": "stable_baselines3:A2C",
    "td3": "stable_baselines3:TD3",
    "sac": "stable_baselines3:SAC",
    "ddpg": "stable_baselines3:DDPG",
    "dqn": "stable_baselines3:DQN",
    "reinforce": "sb3_ppodice.reinforce:REINFORCE",
}

#: Shipped hyperparameter sets: ``default`` are the top-level files, ``paper`` the paper's protocol.
CONF_SETS: dict[str, str] = {"default": "hyperparams", "paper": "hyperparams/paper"}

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
#: Keys every file entry must hold (the zoo reads both).
REQUIRED_KEYS = ("policy", "n_timesteps")
_PYTHON_TAG = "tag:yaml.org,2002:python/"
_LIN_RE = re.compile(r"^lin_(?P<value>.+)$")


class ConfigError(ValueError):
    """
    A hyperparameter file or entry is invalid. The message names the file, the entry and the key.

    :param message: What is wrong and how to fix it
    :param path: The file
    :param env: The entry (env id, ``atari`` or ``default``)
    :param key: The key, dotted for nested keys (``policy_kwargs.activation_fn``)
    """

    def __init__(self, message: str, *, path: str | Path | None = None, env: str | None = None, key: str | None = None):
        self.path = None if path is None else str(path)
        self.env = env
        self.key = key
        self.message = message
        where = [
            part for part in (self.path, None if env is None else f"entry {env!r}", None if key is None else f"key {key!r}")
        ]
        prefix = ", ".join(part for part in where if part)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class LinearSchedule:
    """
    Linear schedule from ``initial_value`` (progress remaining 1) to 0, as rl-zoo3's ``lin_<value>``.

    :param initial_value: The value at the start of training
    """

    def __init__(self, initial_value: float):
        self.initial_value = float(initial_value)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial_value

    def __repr__(self) -> str:
        return f"LinearSchedule({self.initial_value!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LinearSchedule) and other.initial_value == self.initial_value

    def __hash__(self) -> int:
        return hash(("LinearSchedule", self.initial_value))


# --------------------------------------------------------------------------------------------------------------------
# Files and selection


def hyperparams_path(algo: str, conf_set: str = "default") -> Path:
    """
    The shipped file for ``algo`` (package data, found with :mod:`importlib.resources`).

    :param algo: Algorithm name, e.g. ``"ppodice"``
    :param conf_set: ``"default"`` (our settings) or ``"paper"`` (the paper's protocol)
    :return: The file's path (it may not exist: we ship files for some algorithms only)
    """
    if conf_set not in CONF_SETS:
        raise ValueError(f"conf_set={conf_set!r} is not one of {tuple(CONF_SETS)}")
    folder = resources.files("sb3_ppodice").joinpath(CONF_SETS[conf_set])
    return Path(str(folder.joinpath(f"{algo}.yml")))


def shipped_files() -> list[tuple[str, str, Path]]:
    """
    :return: ``(conf_set, algo, path)`` for every shipped hyperparameter file
    """
    found = []
    for conf_set in CONF_SETS:
        for algo in ALGORITHMS:
            path = hyperparams_path(algo, conf_set)
            if path.is_file():
                found.append((conf_set, algo, path))
    return found


def _node_path(node: yaml.Node, trail: tuple[str, ...], seen: set[int]) -> Iterator[tuple[tuple[str, ...], yaml.Node]]:
    """Yield ``(keys leading to it, node)`` for every node of a composed YAML document."""
    if id(node) in seen:
        return
    seen.add(id(node))
    yield trail, node
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            yield from _node_path(key_node, trail, seen)
            yield from _node_path(value_node, (*trail, str(getattr(key_node, "value", "?"))), seen)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            yield from _node_path(item, (*trail, str(i)), seen)


def _reject_python_tags(text: str, path: str) -> None:
    """Find ``!!python/...`` tags before loading, to name the entry and the key they sit under."""
    try:
        document = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        raise ConfigError(f"invalid YAML: {e}", path=path) from e
    if document is None:
        return
    for trail, node in _node_path(document, (), set()):
        if node.tag.startswith(_PYTHON_TAG):
            raise ConfigError(
                f"the tag !!{node.tag.removeprefix('tag:yaml.org,2002:')} (line {node.start_mark.line + 1}) is Python code; "
                "files are plain data: write classes as dotted names, e.g. torch.nn.ReLU",
                path=path,
                env=trail[0] if trail else None,
                key=".".join(trail[1:]) or None,
            )


def read_hyperparams_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """
    Read a zoo-format file with ``yaml.safe_load`` and check its structure (entries are mappings).

    :param path: The YAML file
    :return: Entry name -> entry (raw, not validated)
    """
    path = str(path)
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ConfigError(f"cannot read the file: {e}", path=path) from e
    _reject_python_tags(text, path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"invalid YAML: {e}", path=path) from e
    if not isinstance(data, dict):
        raise ConfigError("expected a mapping of env ids (and 'atari' / 'default') to entries", path=path)
    for env, entry in data.items():
        if not isinstance(env, str):
            raise ConfigError(f"entry names must be strings, got {env!r}", path=path)
        if not isinstance(entry, dict) or not all(isinstance(key, str) for key in entry):
            raise ConfigError("an entry must be a mapping of hyperparameter names to values", path=path, env=env)
    return data


def is_atari(env_id: str) -> bool:
    """
    rl-zoo3's test: the env's entry point is ``AtariEnv``. Atari ids are registered by ``ale_py``, imported here
    if the id is unknown and ``ale_py`` is installed.

    :param env_id: A gymnasium env id
    """
    if env_id not in gym.envs.registry:
        try:
            import ale_py  # type: ignore[import-not-found]

            gym.register_envs(ale_py)
        except ImportError:
            return False
    spec = gym.envs.registry.get(env_id)
    return spec is not None and "AtariEnv" in str(spec.entry_point)


def select_entry(hyperparams_dict: Mapping[str, Any], env_id: str, path: str | Path | None = None) -> str:
    """
    The zoo's selection: the exact env id, else ``atari`` for an Atari env, else ``default``. Never merged.
    An Atari env with neither its own entry nor an ``atari`` one is an error, as in rl-zoo3 (which raises a
    ``KeyError`` there rather than use ``default``).

    :param hyperparams_dict: The file's entries
    :param env_id: The env id
    :param path: The file, for the error message
    :return: The name of the selected entry
    """
    if env_id in hyperparams_dict:
        return env_id
    if is_atari(env_id):
        if "atari" in hyperparams_dict:
            return "atari"
        # rl-zoo3 reads hyperparams_dict["atari"] for an Atari env without an entry of its own: never `default`
        raise ConfigError(
            f"{env_id!r} is an Atari env and the file has neither an entry for it nor an 'atari' entry "
            f"(rl-zoo3 does not fall back to 'default' for Atari envs; entries: {sorted(hyperparams_dict)})",
            path=path,
            env=env_id,
        )
    if "default" in hyperparams_dict:
        return "default"
    raise ConfigError(
        f"no entry for {env_id!r} and no 'default' entry (entries: {sorted(hyperparams_dict)})", path=path, env=env_id
    )


# --------------------------------------------------------------------------------------------------------------------
# Types


def get_algorithm_class(algo: str | type) -> type[BaseAlgorithm]:
    """
    :param algo: Algorithm name (a key of :data:`ALGORITHMS`), a dotted class name, or the class itself
    :return: Its class
    :raises ValueError: If it names no ``BaseAlgorithm`` subclass
    """
    if isinstance(algo, str) and algo in ALGORITHMS:
        module_name, _, class_name = ALGORITHMS[algo].partition(":")
        return getattr(importlib.import_module(module_name), class_name)
    cls: Any = algo
    if isinstance(algo, str):
        if "." not in algo and ":" not in algo:
            raise ValueError(f"unknown algorithm {algo!r}: use one of {sorted(ALGORITHMS)} or a dotted class name")
        try:
            cls = resolve_dotted_name(algo)
        except ImportError as error:
            raise ValueError(str(error)) from None
    if not (isinstance(cls, type) and issubclass(cls, BaseAlgorithm)):
        raise ValueError(f"{algo!r} is not a stable_baselines3 BaseAlgorithm subclass")
    return cls


def _algorithm_name(algo: str | type) -> str:
    return algo.__name__ if isinstance(algo, type) else algo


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


def _policy_keys(policy_class: type) -> dict[str, Any]:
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


def _is_schedule(annotation: Any) -> bool:
    return any(typing.get_origin(arg) is Callable or arg is Callable for arg in _union_args(annotation))


def _class_bounds(annotation: Any) -> list[type]:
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
        match = _LIN_RE.match(value)
        if match is None or not _looks_numeric(match["value"]):
            raise ConfigError(f"{value!r} is neither a number nor a linear schedule 'lin_<initial value>'", key=key, **where)
        return
    if not _matches(value, annotation):
        hint = ""
        if isinstance(value, str) and key in ("policy_kwargs", "normalize", "monitor_kwargs"):
            hint = ": write a YAML mapping, not Python code in a string"
        elif _is_schedule(annotation) or typing.get_origin(annotation) is Callable:
            hint = ": a schedule is written 'lin_<initial value>'"
        elif isinstance(annotation, type) and not isinstance(value, annotation) and key == "action_noise":
            hint = ": use noise_type and noise_std"
        raise ConfigError(f"expected {_describe(annotation)}, got {value!r} ({type(value).__name__}){hint}", key=key, **where)


def resolve_dotted_name(name: str) -> Any:
    """
    Import an object from its dotted name, e.g. ``torch.nn.ReLU`` or ``stable_baselines3.common.torch_layers.NatureCNN``.

    :param name: ``package.module.Attribute`` (attributes may be nested) or ``package.module:Attribute``
    :return: The object
    :raises ImportError: If nothing of that name can be imported
    """
    module_name, colon, attribute = name.partition(":")
    if colon:
        try:
            obj: Any = importlib.import_module(module_name)
            for part in attribute.split("."):
                obj = getattr(obj, part)
            return obj
        except (ImportError, AttributeError, ValueError) as error:
            raise ImportError(f"cannot import {name!r}: {error}") from None
    parts = name.split(".")
    for split in range(len(parts) - 1, 0, -1):
        module_name = ".".join(parts[:split])
        try:
            obj = importlib.import_module(module_name)
        except ImportError:
            continue
        try:
            for attribute in parts[split:]:
                obj = getattr(obj, attribute)
        except AttributeError:
            continue
        return obj
    raise ImportError(f"cannot import {name!r}: expected a dotted name such as torch.nn.ReLU")


def _resolve_class(key: str, value: Any, bounds: list[type], where: dict[str, Any]) -> Any:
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


# --------------------------------------------------------------------------------------------------------------------
# Validation


def _policy_class(algo: str | type, policy: Any, where: dict[str, Any]) -> type:
    algo_class = get_algorithm_class(algo)
    if isinstance(policy, str) and policy in algo_class.policy_aliases:
        return algo_class.policy_aliases[policy]
    if isinstance(policy, str) and "." in policy:
        return _resolve_class("policy", policy, [object], where)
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
        bounds = _class_bounds(allowed[sub_key])
        if bounds and isinstance(sub_value, str):
            _resolve_class(dotted, sub_value, bounds, where)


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
            f"unknown key for {_algorithm_name(algo)} ({hint}known: {', '.join(sorted(allowed))})", key=key, **where
        )
    annotation = allowed[key]
    if key in ZOO_SCHEDULE_KEYS and value is None:
        raise ConfigError("null is rejected by rl-zoo3's schedule parsing: omit the key instead", key=key, **where)
    _check_value(key, value, annotation, _is_schedule(annotation), where)
    bounds = _class_bounds(annotation)
    if bounds and isinstance(value, str):
        _resolve_class(key, value, bounds, where)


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
    policy_class = _policy_class(algo, entry.get("policy", "MlpPolicy"), where)
    if "policy_kwargs" in entry:
        policy_keys = _policy_keys(policy_class)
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


def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None, conf_set: str = "default") -> dict[str, Any]:
    """
    Select and validate the entry for ``env_id`` (zoo semantics: exact id, else ``atari``, else ``default``).

    :param algo: Algorithm name
    :param env_id: Gymnasium env id
    :param path: A zoo-format YAML file (default: the shipped file for ``algo`` in ``conf_set``)
    :param conf_set: Shipped set used when ``path`` is None: ``"default"`` or ``"paper"``
    :return: The validated entry, raw (dotted names and ``lin_`` strings unresolved); a fresh copy
    """
    path = hyperparams_path(algo, conf_set) if path is None else Path(path)
    hyperparams_dict = read_hyperparams_file(path)
    selected = select_entry(hyperparams_dict, env_id, path)
    return validate_entry(algo, hyperparams_dict[selected], path=path, env=selected, required=REQUIRED_KEYS)


# --------------------------------------------------------------------------------------------------------------------
# Resolution


def resolve_hyperparams(
    algo: str | type,
    hyperparams: Mapping[str, Any],
    *,
    for_zoo: bool = False,
    path: str | Path | None = None,
    env: str | None = None,
) -> dict[str, Any]:
    """
    Turn a validated entry into Python objects: dotted class names into classes (top level and in
    ``policy_kwargs``), ``lin_<value>`` into :class:`LinearSchedule`, ``train_freq`` lists into tuples.

    :param algo: Algorithm name, dotted class name or class
    :param hyperparams: A validated entry (see :func:`load_hyperparams`)
    :param for_zoo: Leave what rl-zoo3 resolves itself as it is (the ``lin_`` strings of
        :data:`ZOO_SCHEDULE_KEYS`, wrapper and callback names, ``policy``), so that the zoo sees the same
        values it would read from the file
    :param path: The file, for error messages
    :param env: The entry's name, for error messages
    :return: A new dict
    """
    where: dict[str, Any] = {"path": path, "env": env}
    allowed = algorithm_keys(algo)
    resolved = copy.deepcopy(dict(hyperparams))
    for key, value in resolved.items():
        annotation = allowed.get(key, Any)
        if _is_schedule(annotation) and isinstance(value, str) and not (for_zoo and key in ZOO_SCHEDULE_KEYS):
            match = _LIN_RE.match(value)
            assert match is not None, "validate_entry checks schedule strings"
            resolved[key] = LinearSchedule(float(match["value"]))
            continue
        bounds = _class_bounds(annotation)
        if bounds and isinstance(value, str):
            resolved[key] = _resolve_class(key, value, bounds, where)
    if "policy_kwargs" in resolved:
        policy_class = _policy_class(algo, resolved.get("policy", "MlpPolicy"), where)
        policy_keys = _policy_keys(policy_class)
        policy_kwargs = resolved["policy_kwargs"]
        for sub_key, sub_value in policy_kwargs.items():
            bounds = _class_bounds(policy_keys.get(sub_key, Any))
            if bounds and isinstance(sub_value, str):
                policy_kwargs[sub_key] = _resolve_class(f"policy_kwargs.{sub_key}", sub_value, bounds, where)
    if isinstance(resolved.get("train_freq"), list):
        resolved["train_freq"] = tuple(resolved["train_freq"])
    if not for_zoo and isinstance(resolved.get("policy"), str) and "." in resolved["policy"]:
        resolved["policy"] = _policy_class(algo, resolved["policy"], where)
    return resolved


@dataclass
class ZooSettings:
    """What rl-zoo3 consumes itself from an entry: the environment's construction and the training length."""

    n_timesteps: int
    n_envs: int = 1
    normalize: bool = False
    normalize_kwargs: dict[str, Any] = field(default_factory=dict)
    env_wrapper: Any = None
    vec_env_wrapper: Any = None
    callback: Any = None
    frame_stack: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    monitor_kwargs: dict[str, Any] = field(default_factory=dict)
    noise_type: str | None = None
    noise_std: float | None = None


def split_hyperparams(hyperparams: Mapping[str, Any]) -> tuple[dict[str, Any], ZooSettings]:
    """
    Separate the constructor's keyword arguments from the keys the zoo consumes, as rl-zoo3 does
    (``normalize`` uses the entry's ``gamma``, like the zoo).

    :param hyperparams: A resolved entry (see :func:`resolve_hyperparams`)
    :return: ``(constructor kwargs, zoo settings)``
    """
    kwargs = dict(hyperparams)
    consumed = {key: kwargs.pop(key) for key in list(kwargs) if key in ZOO_KEYS and key not in ("policy", "policy_kwargs")}
    normalize = consumed.pop("normalize", False)
    normalize_kwargs = dict(normalize) if isinstance(normalize, dict) else {}
    if normalize and "gamma" in kwargs:
        normalize_kwargs["gamma"] = kwargs["gamma"]
    settings = ZooSettings(
        n_timesteps=int(consumed.pop("n_timesteps")),
        normalize=bool(normalize),
        normalize_kwargs=normalize_kwargs,
        **consumed,
    )
    return kwargs, settings


def _wrapper_callable(spec: Any) -> Callable[[Any], Any] | None:
    """Chain the wrappers of an ``env_wrapper`` / ``vec_env_wrapper`` value (name, {name: kwargs} or a list)."""
    if spec is None:
        return None
    chain = []
    for item in spec if isinstance(spec, list) else [spec]:
        name, kwargs = next(iter(item.items())) if isinstance(item, dict) else (item, None)
        chain.append((resolve_dotted_name(name) if isinstance(name, str) else name, kwargs or {}))

    def wrap(env: Any) -> Any:
        for wrapper_class, kwargs in chain:
            env = wrapper_class(env, **kwargs)
        return env

    return wrap


def make_vec_env_from_hyperparams(
    env_id: str,
    settings: ZooSettings,
    *,
    n_envs: int | None = None,
    seed: int | None = None,
    eval_env: bool = False,
    monitor_dir: str | None = None,
    vec_env_cls: type[DummyVecEnv] | type[SubprocVecEnv] = DummyVecEnv,
) -> VecEnv:
    """
    Build the vectorised env as rl-zoo3 does: wrappers, ``Monitor``, ``VecNormalize``, frame stacking.

    :param env_id: Gymnasium env id
    :param settings: From :func:`split_hyperparams`
    :param n_envs: Number of envs (default: the entry's ``n_envs``)
    :param seed: Seed of the first env
    :param eval_env: Do not normalise rewards nor update normalisation statistics
    :param monitor_dir: Where ``Monitor`` writes its files
    :param vec_env_cls: ``DummyVecEnv`` or ``SubprocVecEnv``
    """
    is_atari(env_id)  # registers the Atari ids if ale_py is installed
    env = make_vec_env(
        env_id,
        n_envs=settings.n_envs if n_envs is None else n_envs,
        seed=seed,
        env_kwargs=settings.env_kwargs,
        monitor_dir=monitor_dir,
        wrapper_class=_wrapper_callable(settings.env_wrapper),
        vec_env_cls=vec_env_cls,
        monitor_kwargs=settings.monitor_kwargs,
    )
    vec_wrapper = _wrapper_callable(settings.vec_env_wrapper)
    if vec_wrapper is not None:
        env = vec_wrapper(env)
    if settings.normalize:
        normalize_kwargs = dict(settings.normalize_kwargs)
        if eval_env:
            normalize_kwargs.update(norm_reward=False, training=False)
        env = VecNormalize(env, **normalize_kwargs)
    if settings.frame_stack is not None:
        env = VecFrameStack(env, settings.frame_stack)
    return env


def action_noise(settings: ZooSettings, env: VecEnv) -> ActionNoise | None:
    """
    :param settings: From :func:`split_hyperparams`
    :param env: The training env
    :return: The entry's exploration noise (``noise_type`` / ``noise_std``), or None
    """
    if settings.noise_type is None:
        return None
    assert isinstance(env.action_space, gym.spaces.Box), "action noise needs a Box action space"
    n_actions = env.action_space.shape[0]
    sigma = float(settings.noise_std or 0.0) * np.ones(n_actions)
    if settings.noise_type == "normal":
        return NormalActionNoise(mean=np.zeros(n_actions), sigma=sigma)
    return OrnsteinUhlenbeckActionNoise(mean=np.zeros(n_actions), sigma=sigma)


def make_callbacks(settings: ZooSettings) -> list[Any]:
    """
    Instantiate the entry's ``callback`` value as rl-zoo3 does (a dotted name, ``{name: kwargs}`` or a list).

    :param settings: From :func:`split_hyperparams`
    :return: The callbacks (empty without a ``callback`` key)
    """
    spec = settings.callback
    if spec is None:
        return []
    callbacks = []
    for item in spec if isinstance(spec, list) else [spec]:
        name, kwargs = next(iter(item.items())) if isinstance(item, dict) else (item, None)
        cls = resolve_dotted_name(name) if isinstance(name, str) else name
        callbacks.append(cls(**(kwargs or {})))
    return callbacks


def make_model(
    algo: str,
    env_id: str,
    path: str | Path | None = None,
    *,
    conf_set: str = "default",
    overrides: Mapping[str, Any] | None = None,
    n_envs: int | None = None,
    seed: int | None = None,
    verbose: int = 0,
    device: str = "auto",
    tensorboard_log: str | None = None,
) -> tuple[BaseAlgorithm, ZooSettings]:
    """
    Build a model from a hyperparameter file outside rl-zoo3, the way the zoo builds it.
    Precedence: code defaults < selected entry < ``overrides`` (e.g. a sweep point; validated too).

    :param algo: Algorithm name
    :param env_id: Gymnasium env id
    :param path: A zoo-format YAML file (default: the shipped file)
    :param conf_set: Shipped set used when ``path`` is None
    :param overrides: Keys replacing the entry's (raw YAML-style values)
    :param n_envs: Override the entry's ``n_envs``
    :param seed: Seed for the model and the envs
    :param verbose: Verbosity of the model
    :param device: Torch device
    :param tensorboard_log: Tensorboard folder
    :return: ``(model, settings)``; ``settings.n_timesteps`` is the training length, ``settings.callback`` the
        entry's callbacks (not instantiated)
    """
    path = hyperparams_path(algo, conf_set) if path is None else Path(path)
    hyperparams_dict = read_hyperparams_file(path)
    selected = select_entry(hyperparams_dict, env_id, path)
    entry = {**hyperparams_dict[selected], **(overrides or {})}
    raw = validate_entry(algo, entry, path=path, env=selected, required=REQUIRED_KEYS)
    kwargs, settings = split_hyperparams(resolve_hyperparams(algo, raw, path=path, env=selected))
    env = make_vec_env_from_hyperparams(env_id, settings, n_envs=n_envs, seed=seed)
    noise = action_noise(settings, env)
    if noise is not None:
        kwargs["action_noise"] = noise
    model = get_algorithm_class(algo)(
        env=env, seed=seed, verbose=verbose, device=device, tensorboard_log=tensorboard_log, **kwargs
    )
    return model, settings
