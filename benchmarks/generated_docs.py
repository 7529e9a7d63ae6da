"""
The one command behind each generated doc block: rewrite the block between two markers, or check that the committed
block equals a regeneration (what the tests run). Used by every ``*_report.py`` / ``*_doc.py`` script here that
writes a doc block.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path


def check_or_write(
    argv: Sequence[str] | None, doc: Path, begin: str, end: str, block: Callable[[bool], str], description: str | None
) -> int:
    """
    :param block: Builds the block (markers included); its argument says whether to draw the figures too
    :return: 0, or 1 with ``--check`` when the committed block differs from a regeneration
    """
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare the committed block with a regeneration")
    args = parser.parse_args(argv)
    text = doc.read_text()
    start = text.index(begin)
    stop = text.index(end, start) + len(end)  # the end marker after this block's begin (a doc may hold several)
    fresh = block(not args.check)
    if args.check:
        if text[start:stop] != fresh:
            print(f"{doc.name} differs from a regeneration: run python {sys.argv[0]}", file=sys.stderr)
            return 1
        return 0
    doc.write_text(text[:start] + fresh + text[stop:])
    print(f"wrote {doc}")
    return 0
