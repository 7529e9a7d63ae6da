"""Run every doc generator of :mod:`devtools.docs`: ``python -m devtools.docs [--check]``."""

import sys
from importlib import import_module

from devtools.docs import MODULES


def main(argv: list[str] | None = None) -> int:
    """:return: The worst exit code of the generators (1 with ``--check`` when a block is stale)"""
    return max(import_module(f"devtools.docs.{name}").main(argv) for name in MODULES)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
