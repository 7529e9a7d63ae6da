"""Optional features' tests: skipped when their extra is missing, failed instead when ``SB3_PPODICE_REQUIRE_EXTRAS=1``
(what ``.ci/run`` sets, so that a test of an optional feature cannot be silently skipped in CI)."""

import importlib
import importlib.util
import os
from types import ModuleType

import pytest


def required() -> bool:
    """:return: Whether missing extras fail the tests (``SB3_PPODICE_REQUIRE_EXTRAS=1``)"""
    return os.environ.get("SB3_PPODICE_REQUIRE_EXTRAS") == "1"


def missing(*modules: str) -> list[str]:
    """:return: The modules of ``modules`` that cannot be imported"""
    return [name for name in modules if importlib.util.find_spec(name.split(".")[0]) is None]


def import_extra(module: str, extra: str) -> ModuleType:
    """Import ``module`` of the extra ``extra``, or skip (fail when required) with the install command."""
    if missing(module) and not required():
        pytest.skip(f"{module} not installed (pip install 'sb3-ppodice[{extra}]')", allow_module_level=True)
    return importlib.import_module(module)


def skip_unless(extra: str, *modules: str) -> None:
    """Skip (fail when required) unless every module of ``modules`` is importable."""
    absent = missing(*modules)
    if absent:
        message = f"needs the {extra} extra (missing {absent}): pip install 'sb3-ppodice[{extra}]'"
        if required():
            pytest.fail(message)
        pytest.skip(message, allow_module_level=True)
