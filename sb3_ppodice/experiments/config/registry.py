"""Algorithm names (as on the zoo's ``--algo``) and dotted class names, resolved to classes."""

import importlib
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

#: Algorithm names (as on the zoo's ``--algo``) and where their classes live.
ALGORITHMS: dict[str, str] = {
    "ppodice": "sb3_ppodice.ppodice:PPODICE",
    "ppo": "stable_baselines3:PPO",
    "a2c": "stable_baselines3:A2C",
    "td3": "stable_baselines3:TD3",
    "sac": "stable_baselines3:SAC",
    "ddpg": "stable_baselines3:DDPG",
    "dqn": "stable_baselines3:DQN",
    "reinforce": "sb3_ppodice.stepsize.reinforce:REINFORCE",
}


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


def algorithm_name(algo: str | type) -> str:
    return algo.__name__ if isinstance(algo, type) else algo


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
