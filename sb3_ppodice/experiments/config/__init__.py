"""
Zoo-style YAML hyperparameters: reading and selecting (:mod:`.files`), validating (:mod:`.checks`) and
building (:mod:`.build`).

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

from sb3_ppodice.experiments.config.build import (
    SpacesOnlyVecEnv,
    ZooSettings,
    action_noise,
    make_callbacks,
    make_model,
    load_normalization,
    make_vec_env_from_hyperparams,
    resolve_hyperparams,
    split_hyperparams,
)
from sb3_ppodice.experiments.config.checks import ZOO_KEYS, ZOO_SCHEDULE_KEYS, algorithm_keys, check_value, validate_entry
from sb3_ppodice.experiments.config.errors import ConfigError
from sb3_ppodice.experiments.config.files import (
    CONF_SETS,
    REQUIRED_KEYS,
    hyperparams_path,
    is_atari,
    load_hyperparams,
    read_hyperparams_file,
    select_entry,
    shipped_files,
)
from sb3_ppodice.experiments.config.registry import ALGORITHMS, get_algorithm_class, resolve_dotted_name
from sb3_ppodice.experiments.config.schedules import LinearSchedule

__all__ = [
    "ALGORITHMS",
    "CONF_SETS",
    "REQUIRED_KEYS",
    "ZOO_KEYS",
    "ZOO_SCHEDULE_KEYS",
    "ConfigError",
    "LinearSchedule",
    "SpacesOnlyVecEnv",
    "ZooSettings",
    "action_noise",
    "algorithm_keys",
    "check_value",
    "get_algorithm_class",
    "hyperparams_path",
    "is_atari",
    "load_hyperparams",
    "load_normalization",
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
