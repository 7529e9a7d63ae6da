"""
Names that moved out of a module of the algorithm that still exists, when ``ppodice.py`` and ``discriminator.py`` were
split by job. The old imports keep working for a release, with a ``DeprecationWarning`` naming the new module; the
modules' own ``__getattr__`` asks :func:`moved_attribute`. No saved model names them (models pickle none of these).
"""

import importlib
import warnings
from typing import Any

#: (old module, name) -> the module that holds the name now
MOVED_NAMES: dict[tuple[str, str], str] = {
    **{
        ("sb3_ppodice.ppodice.discriminator", name): "sb3_ppodice.ppodice.disc_trainer"
        for name in ("DiscriminatorTrainer", "ACTIVE_THRESHOLD", "adam_step_", "decay_")
    },
    **{
        ("sb3_ppodice.ppodice.ppodice", name): "sb3_ppodice.ppodice.disc_inputs"
        for name in ("DISC_FEATURE_EPS", "DISC_FEATURE_CLIP", "DISC_FEATURE_WINDOW")
    },
}


def moved_attribute(module: str, name: str) -> Any:
    """
    :param module: The module asked (its ``__name__``)
    :param name: The attribute it does not have
    :return: The attribute from the module that holds it now, with a ``DeprecationWarning``
    :raises AttributeError: When ``name`` did not move out of ``module``
    """
    new = MOVED_NAMES.get((module, name))
    if new is None:
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    warnings.warn(f"{module}.{name} moved to {new}.{name}", DeprecationWarning, stacklevel=3)
    return getattr(importlib.import_module(new), name)
