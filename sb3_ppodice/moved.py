"""
Modules that moved when the package was split into its three products (the algorithm, the harness, the study). Their
old names still import, with a ``DeprecationWarning`` naming the new module, so that a model or checkpoint saved
before the move (its pickled schedules and policies name the old modules) still loads, and old imports keep working
for a release. Nothing is imported until an old name is asked for.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import ModuleType

__all__ = ["MOVED", "install", "new_name"]

#: Old module (or package prefix) -> where it lives now
MOVED: dict[str, str] = {
    "sb3_ppodice.experiments.stepsize": "sb3_ppodice.stepsize",
    "sb3_ppodice.common.config": "sb3_ppodice.experiments.config",
    "sb3_ppodice.common.arguments": "sb3_ppodice.experiments.arguments",
    "sb3_ppodice.common.envs.ant_flip": "sb3_ppodice.common.wrappers",
    "sb3_ppodice.common.envs": "sb3_ppodice.stepsize.envs",
    "sb3_ppodice.common.policies": "sb3_ppodice.stepsize.policies",
    "sb3_ppodice.reinforce.reinforce": "sb3_ppodice.stepsize.reinforce",
    "sb3_ppodice.reinforce": "sb3_ppodice.stepsize.reinforce",
    "sb3_ppodice.cli": "sb3_ppodice.experiments.cli",
    "sb3_ppodice.zoo": "sb3_ppodice.experiments.zoo",
    "sb3_ppodice.evaluate": "sb3_ppodice.experiments.evaluate",
}


def new_name(name: str) -> str | None:
    """:return: The module an old name now stands for (the longest moved prefix wins), or None"""
    for old in sorted(MOVED, key=len, reverse=True):
        if name == old or name.startswith(old + "."):
            return MOVED[old] + name[len(old) :]
    return None


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old names and fills each with the new module's namespace (the same objects: classes unpickle)."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> importlib.machinery.ModuleSpec | None:
        if new_name(fullname) is None:
            return None
        return importlib.util.spec_from_loader(fullname, self, is_package=True)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return None

    def exec_module(self, module: ModuleType) -> None:
        target = new_name(module.__name__)
        assert target is not None
        warnings.warn(f"{module.__name__} moved to {target}: import it from there", DeprecationWarning, stacklevel=2)
        real = importlib.import_module(target)
        module.__dict__.update({k: v for k, v in vars(real).items() if k not in ("__name__", "__spec__", "__loader__")})
        if not hasattr(module, "__path__"):
            module.__path__ = []  # old submodules are found by this finder, not on a path


def install() -> None:
    """Put the alias finder first on ``sys.meta_path`` (idempotent)."""
    if not any(isinstance(finder, _Alias) for finder in sys.meta_path):
        sys.meta_path.insert(0, _Alias())
