"""
:class:`EntropyCollapseCallback`: child of :class:`~.diagnostics.PolicyDiagnosticsCallback`; warns (and can stop
training) when the discretised entropy stays below a fraction of its initial value.
"""

import math
import warnings

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ppodice.common.callbacks.diagnostics import PolicyDiagnosticsCallback
from sb3_ppodice.common.callbacks.rows import CsvPath, CsvRows
from sb3_ppodice.common.ranges import REAL, Range, check_number

__all__ = ["EntropyCollapseCallback", "EntropyCollapseDetector", "EntropyCollapseWarning"]


# ------------------------------------------------------------------------------------------------
# Entropy collapse
# ------------------------------------------------------------------------------------------------
class EntropyCollapseWarning(UserWarning):
    """Issued by :class:`EntropyCollapseCallback` when the discretised entropy has collapsed."""


class EntropyCollapseDetector:
    """
    The collapse rule on a sequence of updates, without SB3: collapse is detected at the ``window``-th
    consecutive update whose entropy is below ``fraction * initial`` while the mean return is below
    ``return_threshold`` (a missing return, None, counts as below: nothing has been achieved yet).

    :param fraction: Fraction of the initial entropy, in (0, 1)
    :param window: Number of consecutive updates, >= 1
    :param return_threshold: Collapse counts only while the mean return is below this
    :param initial: Initial entropy; None: the first value passed to :meth:`update`
    """

    def __init__(self, fraction: float, window: int, return_threshold: float = math.inf, initial: float | None = None) -> None:
        check_number("fraction", fraction, REAL)
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction must be in the open interval (0, 1), got {fraction!r}")
        check_number("window", window, Range(1, integer=True))
        check_number("return_threshold", return_threshold, REAL)
        self.fraction = float(fraction)
        self.window = int(window)
        self.return_threshold = float(return_threshold)
        self.reset(initial)

    def reset(self, initial: float | None = None) -> None:
        """
        Start over, as if new (the parameters are kept).

        :param initial: Initial entropy; None: the first value passed to :meth:`update`
        """
        self.initial = initial
        self.n_updates = 0
        self.n_below = 0
        self.collapsed = False
        # 0-based index of the update at which collapse was detected
        self.detected_at: int | None = None

    def update(self, value: float, mean_return: float | None = None) -> bool:
        """
        :param value: Entropy after this update
        :param mean_return: Mean episode return now (None: no episode finished yet)
        :return: True at the update where collapse is detected (once)
        """
        if self.initial is None:
            self.initial = value
        below = value < self.fraction * self.initial and (mean_return is None or mean_return < self.return_threshold)
        self.n_below = self.n_below + 1 if below else 0
        self.n_updates += 1
        if not self.collapsed and self.n_below >= self.window:
            self.collapsed = True
            self.detected_at = self.n_updates - 1
            return True
        return False


class EntropyCollapseCallback(BaseCallback):
    """
    Detect the "cliff of overcommitment": the discretised action entropy stays below ``fraction`` of its
    initial value (the policy before the first update) for ``window`` consecutive diagnosed updates while
    the mean episode return (SB3's ``rollout/ep_rew_mean``, over ``model.ep_info_buffer``) is below
    ``return_threshold``. Then it warns (:class:`EntropyCollapseWarning`), records
    ``diagnostics/collapse_timestep`` (the timestep of the update where the rule fired, see
    :class:`PolicyDiagnosticsCallback`) and, with ``stop_training``, stops training at the next step.

    Use it as the child of a :class:`PolicyDiagnosticsCallback`, which computes the entropy::

        PolicyDiagnosticsCallback(callback_after_update=EntropyCollapseCallback(fraction=0.2, window=5))

    Reuse. A fresh run (``reset_num_timesteps=True``, ``num_timesteps == 0`` at ``_on_training_start``)
    resets the detector, ``collapse_timestep`` and ``collapse_iteration`` (and the parent takes a new
    initial entropy). A continued run (``reset_num_timesteps=False``) keeps them: the run counts as
    collapsed once detected, the consecutive count goes on, and with ``stop_training`` a continued run
    after a detected collapse stops at its first step.

    :param fraction: Fraction of the initial discretised entropy, in (0, 1)
    :param window: Number of consecutive diagnosed updates, >= 1
    :param return_threshold: Collapse counts only while the mean return is below this (default: always)
    :param stop_training: Stop training when collapse is detected
    :param csv_path: Append one row per diagnosed update to this CSV file; ``"auto"``:
        ``entropy_collapse.csv`` in the logger's folder (see :class:`PolicyDiagnosticsCallback`); None: no CSV
    :param verbose: Verbosity level: 0 no output, 1 a line when collapse is detected
    """

    def __init__(
        self,
        fraction: float = 0.5,
        window: int = 5,
        return_threshold: float = math.inf,
        stop_training: bool = False,
        csv_path: CsvPath = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        self.detector = EntropyCollapseDetector(fraction, window, return_threshold)
        self.stop_training = stop_training
        self.collapse_timestep: int | None = None
        self.collapse_iteration: int | None = None
        self._csv = CsvRows(
            csv_path,
            ["timesteps", "iteration", "discretized_entropy", "initial", "ratio", "mean_return", "n_below", "collapsed"],
            "entropy_collapse.csv",
        )

    @property
    def collapsed(self) -> bool:
        return self.detector.collapsed

    def _init_callback(self) -> None:
        if not isinstance(self.parent, PolicyDiagnosticsCallback):
            raise ValueError(
                f"{type(self).__name__} reads the entropy from a PolicyDiagnosticsCallback: "
                "pass it as PolicyDiagnosticsCallback(callback_after_update=...)"
            )
        self._csv.open(self.logger.get_dir())

    def _on_training_start(self) -> None:
        assert isinstance(self.parent, PolicyDiagnosticsCallback)
        if self.model.num_timesteps == 0:  # a fresh run: start over
            self.detector.reset()
            self.collapse_timestep = self.collapse_iteration = None
        elif self.stop_training and self.detector.collapsed:
            self.parent._continue_training = False  # a continued run after the collapse: stop at once

    def _mean_return(self) -> float | None:
        buffer = self.model.ep_info_buffer
        return float(np.mean([info["r"] for info in buffer])) if buffer else None

    def _on_step(self) -> bool:
        # Called by the parent after each diagnosed update
        assert isinstance(self.parent, PolicyDiagnosticsCallback)
        diagnostics = self.parent.last_diagnostics
        if diagnostics is None or diagnostics.discretized_entropy is None:
            return True
        if self.detector.initial is None:
            self.detector.initial = self.parent.initial_discretized_entropy
        mean_return = self._mean_return()
        fired = self.detector.update(diagnostics.discretized_entropy, mean_return)
        initial = self.detector.initial
        ratio = diagnostics.discretized_entropy / initial if initial else float("nan")
        self.logger.record("diagnostics/entropy_ratio", ratio)
        self.logger.record("diagnostics/entropy_collapsed", int(self.detector.collapsed))
        if fired:
            self.collapse_timestep, self.collapse_iteration = diagnostics.timesteps, diagnostics.iteration
            self.logger.record("diagnostics/collapse_timestep", self.collapse_timestep)
            message = (
                f"Entropy collapse at timestep {self.collapse_timestep} (update {self.collapse_iteration}): "
                f"discretised entropy {diagnostics.discretized_entropy:.4g} < {self.detector.fraction} x initial "
                f"{initial:.4g} for {self.detector.window} updates, mean return {mean_return}"
            )
            warnings.warn(message, EntropyCollapseWarning)
            if self.verbose >= 1:
                print(message + (": stopping training" if self.stop_training else ""))
        self._csv.add(
            {
                "timesteps": diagnostics.timesteps,
                "iteration": diagnostics.iteration,
                "discretized_entropy": diagnostics.discretized_entropy,
                "initial": initial,
                "ratio": ratio,
                "mean_return": mean_return,
                "n_below": self.detector.n_below,
                "collapsed": int(self.detector.collapsed),
            }
        )
        self._csv.flush()
        return not (self.stop_training and self.detector.collapsed)
