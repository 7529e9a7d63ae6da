"""``lin_<value>`` strings: linear schedules, as rl-zoo3 writes them."""

import re

LIN_RE = re.compile(r"^lin_(?P<value>.+)$")


class LinearSchedule:
    """
    Linear schedule from ``initial_value`` (progress remaining 1) to 0, as rl-zoo3's ``lin_<value>``.

    :param initial_value: The value at the start of training
    """

    def __init__(self, initial_value: float):
        self.initial_value = float(initial_value)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial_value

    def __repr__(self) -> str:
        return f"LinearSchedule({self.initial_value!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LinearSchedule) and other.initial_value == self.initial_value

    def __hash__(self) -> int:
        return hash(("LinearSchedule", self.initial_value))
