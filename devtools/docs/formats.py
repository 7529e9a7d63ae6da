"""The number formats the generated tables share ("-" or "n/a" where a value is missing or not finite)."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["difference_cell", "median_band", "num", "rate", "sig"]


def _missing(x: float | None) -> bool:
    return x is None or not math.isfinite(x)


def rate(x: float) -> str:
    """:return: ``x`` with two decimals (a success rate), or a dash"""
    return "-" if _missing(x) else f"{x:.2f}"


def sig(x: float | None, digits: int = 2) -> str:
    """:return: ``x`` to ``digits`` significant digits, or a dash"""
    return "-" if _missing(x) else f"{x:.{digits}g}"


def num(x: float | None, digits: int = 0) -> str:
    """:return: ``x`` with thousands separators and ``digits`` decimals, or n/a"""
    return "n/a" if _missing(x) else f"{x:,.{digits}f}"


def median_band(values: Any, digits: int = 3) -> str:
    """``median (10th-90th percentile)`` of a pandas Series, each to ``digits`` decimals."""
    return f"{values.median():.{digits}f} ({values.quantile(0.1):.{digits}f}-{values.quantile(0.9):.{digits}f})"


def difference_cell(row: Any) -> str:
    """
    ``difference [low, high]`` of a comparison row (``analysis.comparison_table``), or ``difference (one seed: no
    interval)`` when a side has one seed: the bootstrap would then resample the other side alone.
    """
    if row["n_a"] > 1 and row["n_b"] > 1:
        return f"{num(row['difference'])} [{num(row['difference_low'])}, {num(row['difference_high'])}]"
    return f"{num(row['difference'])} (one seed: no interval)"
