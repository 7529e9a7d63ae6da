"""
Numeric ranges, and the one way the algorithm's layer checks a number (the harness's layers add their typed models
on top): :func:`check_number` for the parameters of ``PPODICE`` and of the callbacks, and a table of the ranges of
the hyperparameters that SB3 lets through unchecked (or checks by ``assert``), read by every entry point (the YAML
configs and sweep specs through :func:`sb3_ppodice.experiments.config.check_value`, and the ``PPODICE``
constructor). A value outside its range is refused by a ``ValueError`` naming the key, the value and the range.
"""

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Range:
    """A closed, open or half-open interval, optionally of integers."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    allow_inf: bool = False  # +inf allowed (``max_grad_norm``: SB3's "no clipping")

    def contains(self, value: float) -> bool:
        """:return: Whether ``value`` lies in the range"""
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return False
        return not self.integer or float(value).is_integer()

    def describe(self) -> str:
        """:return: ``"an integer >= 1"``, ``"a number in [0, 1]"``, ``"a number > 0"``, ..."""
        kind = "an integer" if self.integer else "a number"
        if self.low is None and self.high is None:
            return f"{kind} (not NaN)"
        if self.low is not None and self.high is not None:
            return f"{kind} in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}{')' if self.high_open else ']'}"
        if self.low is not None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        assert self.high is not None
        return f"{kind} {'<' if self.high_open else '<='} {self.high:g}"


POSITIVE = Range(0.0, low_open=True)
NON_NEGATIVE = Range(0.0)
#: Any number but NaN (infinities included)
REAL = Range(allow_inf=True)
#: Key -> its range. ``ent_coef`` is left free (SB3 accepts a negative bonus; some studies use one).
RANGES: dict[str, Range] = {
    "n_envs": Range(1, integer=True),
    "n_timesteps": POSITIVE,
    "n_steps": Range(1, integer=True),
    "batch_size": Range(1, integer=True),
    "n_epochs": Range(1, integer=True),
    "learning_rate": POSITIVE,
    "clip_range": POSITIVE,
    "clip_range_vf": POSITIVE,
    "gae_lambda": Range(0.0, 1.0),
    "gamma": Range(0.0, 1.0),
    "max_grad_norm": Range(0.0, low_open=True, allow_inf=True),
    "target_kl": POSITIVE,
    "vf_coef": Range(0.0),
    "tau": Range(0.0, 1.0, low_open=True),
    "buffer_size": Range(1, integer=True),
}


#: Tighter ranges for the PPO family: SB3's PPO asserts ``batch_size > 1`` (an advantage normalised over one sample)
PPO_RANGES: dict[str, Range] = {"batch_size": Range(2, integer=True)}


def _number(value: Any) -> float | None:
    """The number a value stands for: itself, the start of a ``lin_<x>`` string or schedule, or None."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, numbers.Real):  # numpy's integers and floats too
        return float(value)
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            return float(value[len("lin_") :])
        except ValueError:
            return None  # the type check names a malformed schedule string
    start = getattr(value, "initial_value", None)  # sb3_ppodice.experiments.config.LinearSchedule (the YAML's lin_<x>)
    return float(start) if isinstance(start, (int, float)) and not isinstance(start, bool) else None


def out_of_range(key: str, value: Any, ppo_family: bool = False) -> str | None:
    """
    :param key: A hyperparameter name (keys without a range pass)
    :param value: Its value (None, callables and non-numbers pass: their types are checked elsewhere)
    :param ppo_family: Apply :data:`PPO_RANGES` too (PPO and its subclasses)
    :return: ``"must be <range>"`` when the value lies outside its key's range, else None
    """
    bounds = (PPO_RANGES.get(key) if ppo_family else None) or RANGES.get(key)
    if bounds is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        return f"must be {bounds.describe()}, not a bool"
    number = _number(value)
    if number is None or ((math.isfinite(number) or (bounds.allow_inf and number == math.inf)) and bounds.contains(number)):
        return None
    return f"must be {bounds.describe()}"


def check_number(name: str, value: Any, bounds: Range, *, allow_none: bool = False, note: str | None = None) -> None:
    """
    :param name: The parameter, for the message
    :param value: Its value: an integer (not a bool) for an integer range, else any real number; finite unless
        ``bounds.allow_inf`` (then infinities pass, NaN never)
    :param bounds: Its range
    :param allow_none: None is allowed too
    :param note: What the parameter is, appended to the message
    :raises ValueError: ``"<name>=<value> must be [finite, ]<range>[ or None][ (<note>)]"``
    """
    if value is None and allow_none:
        return
    is_bool = isinstance(value, (bool, np.bool_))
    typed = isinstance(value, (numbers.Integral if bounds.integer else numbers.Real)) and not is_bool
    number = float(value) if typed else math.nan
    if not math.isnan(number) and (math.isfinite(number) or bounds.allow_inf) and bounds.contains(number):
        return
    allowed = bounds.describe() + (" or None" if allow_none else "") + (f" ({note})" if note else "")
    infinite = math.isinf(number) and not bounds.allow_inf
    raise ValueError(f"{name}={value!r} must be {'finite, ' if infinite else ''}{allowed}")


def check_range(key: str, value: Any, ppo_family: bool = False) -> None:
    """:raises ValueError: ``"<key>=<value> must be <range>"`` (see :func:`out_of_range`)"""
    problem = out_of_range(key, value, ppo_family)
    if problem is not None:
        raise ValueError(f"{key}={value!r} {problem}")
