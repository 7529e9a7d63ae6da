"""
PPODICE's settings on the batched engine and the numbers one update logs per agent (:mod:`~.dice` uses them).
"""

import math
from dataclasses import dataclass, field
from typing import ClassVar

import torch as th

from sb3_ppodice.ppodice.settings import DISC_STEP_BUDGET
from sb3_ppodice.stepsize.batched.policies import HIDDEN, Policy

#: The engine's estimators (PPODICE's ``"auto"`` is not one: the engine's panels name theirs, ``"joint"`` by default)
ENGINE_ESTIMATORS = ("joint", "chain")

__all__ = ["N_MOVES", "DiceLog", "DiceSettings"]

#: The two-goal world's moves (the softmax policy's actions)
N_MOVES = 9


@dataclass(frozen=True)
class DiceSettings:
    """
    PPODICE's parameters on the engine (defaults: PPODICE's, but ``gamma``, which the study's PPO sets to 1).

    :param gamma: The divergence's discount (PPODICE's ``disc_gamma``), in ``[0, 1)``
    :param hidden: The discriminator's hidden layers; None: ``()`` (linear) on the tile coding, ``(32, 32)`` on
        the position
    :param n_disc_steps: K, discriminator steps per minibatch
    :param dice_lambda: ``"target"`` or a fixed float >= 0
    :param target_divergence: The divergence per update that the target mode holds
    :param step_budget: ``disc_lr_factor="auto"``'s movement budget per update, without PPODICE's fan-in rule: the
        linear discriminator reads the tile coding, whose rows have only ``n_tilings`` of its features on, and the
        2 x 32 one the 2 coordinates, so no unit sums more than 64 non-zero inputs
    :param ortho_coef: Weight of the orthogonality penalty on the discriminator's weights
    :param max_grad_norm: The discriminator's gradient-norm clip
    :param recycle_threshold: ReDo's threshold (None: no recycling)
    :param divergence_estimator: ``"joint"`` (a discriminator ``g(s, a)`` on state-action pairs; the engine's default
        and PPODICE's) or ``"chain"`` (PPODICE's ``divergence_estimator="chain"``: a state-only
        discriminator for the state shift plus the policy's own KL per state in closed form, :mod:`~.chain`)
    """

    gamma: float = 0.99
    hidden: tuple[int, ...] | None = None
    n_disc_steps: int = 1
    dice_lambda: float | str = "target"
    target_divergence: float = 0.1
    step_budget: float = DISC_STEP_BUDGET
    ortho_coef: float = 1e-4
    max_grad_norm: float = 0.5
    recycle_threshold: float | None = 0.025
    divergence_estimator: str = "joint"

    def __post_init__(self) -> None:
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma={self.gamma!r} must be in [0, 1) (the divergence weights s0 by 1 - gamma)")
        if self.n_disc_steps < 1:
            raise ValueError(f"n_disc_steps={self.n_disc_steps!r} must be >= 1")
        if isinstance(self.dice_lambda, str):
            if self.dice_lambda != "target":
                raise ValueError(f"dice_lambda={self.dice_lambda!r} is not supported: use 'target' or a float >= 0")
        elif not (math.isfinite(self.dice_lambda) and self.dice_lambda >= 0):
            raise ValueError(f"dice_lambda={self.dice_lambda!r} must be 'target' or a finite float >= 0")
        if not self.target_divergence > 0:
            raise ValueError(f"target_divergence={self.target_divergence!r} must be > 0")
        if self.recycle_threshold is not None and not 0 <= self.recycle_threshold < 1:
            raise ValueError(f"recycle_threshold={self.recycle_threshold!r} must be in [0, 1) or None")
        if self.divergence_estimator not in ENGINE_ESTIMATORS:
            raise ValueError(f"divergence_estimator={self.divergence_estimator!r} is not one of {list(ENGINE_ESTIMATORS)}")
        if self.hidden is not None and not all(int(width) > 0 for width in self.hidden):
            raise ValueError(f"hidden={self.hidden!r} must be positive layer widths")

    @property
    def n_outputs(self) -> int:
        """The discriminator's outputs: one per move (joint, the Q-style head) or one (chain: ``g(s)``)"""
        return 1 if self.divergence_estimator == "chain" else N_MOVES

    def layers(self, policy: Policy) -> tuple[int, ...]:
        """:return: The hidden layers for ``policy``'s approximator"""
        if self.hidden is not None:
            return tuple(self.hidden)
        return () if policy.approximator == "linear" else HIDDEN


@dataclass
class DiceLog:
    """
    One update's numbers per agent (in the agents' order when the update was called), float64 ``(N,)``.

    :param heldout: The estimate on the fresh episodes before the update (true divergence 0)
    :param active: The fraction of hidden units active on at least one step (NaN: a linear discriminator)
    :param recycled: Units recycled
    :param divergence: The estimate over the whole iteration after the update
    :param lam: The lambda the update used
    :param minibatch_divergence: Mean over the minibatches of the estimate after their discriminator steps
    :param policy_kl: The chain rule's policy part of ``divergence``, the mean closed-form KL per step (NaN: joint)
    """

    heldout: th.Tensor
    active: th.Tensor
    recycled: th.Tensor
    divergence: th.Tensor
    lam: th.Tensor
    minibatch_divergence: th.Tensor = field(default_factory=lambda: th.zeros(0))
    policy_kl: th.Tensor = field(default_factory=lambda: th.zeros(0))

    #: The per-agent fields, which the update permutes back to the agents' order
    FIELDS: ClassVar[tuple[str, ...]] = (
        "heldout",
        "active",
        "recycled",
        "divergence",
        "lam",
        "minibatch_divergence",
        "policy_kl",
    )
