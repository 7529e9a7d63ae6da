"""The sweep's live progress line: runs done / running / failed, per-run progress and a cost-weighted ETA."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import IO

from sb3_ppodice.experiments.integration import estimate_seconds
from sb3_ppodice.experiments.spec import RunSpec

__all__ = ["Progress", "short_duration"]


class Progress:
    """
    Live progress on a stream: runs done/running/failed, per-run progress, ETA. Redraws one line on a terminal,
    prints a line every ``period`` seconds (and on each finished run) otherwise. The ETA weighs each run by
    its estimated cost (a PPODICE step costs more than a PPO step), scaled by the speed observed so far.

    :param runs: Runs to do in this invocation
    :param stream: Where to write (default ``sys.stderr``)
    :param period: Seconds between lines when not on a terminal
    """

    def __init__(self, runs: Sequence[RunSpec], stream: IO[str] | None = None, period: float = 15.0):
        self.total = len(runs)
        self.costs = {
            run.run_id: estimate_seconds(run.algo_class, run.env_id, run.n_timesteps, run.evaluation) for run in runs
        }
        self.total_cost = max(1e-9, sum(self.costs.values()))
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period = 0.5 if self.tty else period
        self.start = time.time()
        self._last = 0.0

    def update(
        self, done: int, failed: int, running: dict[str, tuple[int, int]], finished: Sequence[str], force: bool = False
    ) -> None:
        """
        :param done: Runs finished ok
        :param failed: Runs failed
        :param running: Run id -> (timesteps, total)
        :param finished: Ids of the runs finished (ok or failed) in this invocation
        :param force: Print now
        """
        now = time.time()
        if not force and now - self._last < self.period:
            return
        self._last = now
        work = sum(self.costs.get(run_id, 0.0) for run_id in finished)
        work += sum(self.costs.get(run_id, 0.0) * step / max(1, total) for run_id, (step, total) in running.items())
        elapsed = now - self.start
        eta = "?" if work <= 0 else short_duration(elapsed * (self.total_cost - work) / work)
        per_run = " ".join(
            f"{run_id.split('/')[0]}/{run_id.split('/')[-1]}:{step * 100 // max(1, total)}%"
            for run_id, (step, total) in sorted(running.items())
        )
        line = f"[sweep] {done + failed}/{self.total} done ({failed} failed), {len(running)} running {per_run} | ETA {eta}"
        if self.tty:
            self.stream.write("\r" + line[:200].ljust(120))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line on a terminal."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def short_duration(seconds: float) -> str:
    """:return: ``42s``, ``17min`` or ``3.4h``"""
    seconds = max(0.0, seconds)
    if seconds < 120:
        return f"{seconds:.0f}s"
    if seconds < 7200:
        return f"{seconds / 60:.0f}min"
    return f"{seconds / 3600:.1f}h"
