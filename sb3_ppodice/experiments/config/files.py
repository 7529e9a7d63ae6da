"""Reading zoo-format hyperparameter files (``yaml.safe_load`` only) and selecting one entry, as rl-zoo3 does."""

from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml

from sb3_ppodice.experiments.config.checks import validate_entry
from sb3_ppodice.experiments.config.errors import ConfigError
from sb3_ppodice.experiments.config.registry import ALGORITHMS

#: Shipped hyperparameter sets: ``default`` are the top-level files, ``paper`` the paper's protocol.
CONF_SETS: dict[str, str] = {"default": "hyperparams", "paper": "hyperparams/paper"}


#: Keys every file entry must hold (the zoo reads both).
REQUIRED_KEYS = ("policy", "n_timesteps")


_PYTHON_TAG = "tag:yaml.org,2002:python/"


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
