"""
The chain rule's two parts, one at a time: which of them makes ``divergence_estimator="chain"`` end far below PPO
on Hopper-v5 at learning rate 1e-3 (docs/defaults.md, "The chain rule at 1M").

The chain rule's policy term is ``lambda`` times the gradient of two parts: the closed-form policy KL per state,
and the state part, whose gradient runs through the probability ratios. Each class here drops one part from the
policy's gradient and keeps everything else as ``PPODICE(divergence_estimator="chain")`` does it: the state-only
discriminator is trained, the estimate (both parts) is logged and steers the target lambda, the health check runs.
So a run of each at the chain arm's settings tells whether the loss comes with the KL penalty, with the state
part, or with neither (then: chance, or something outside the term).

They run through the harness by dotted name (``benchmarks/chain_ablation.yml``, with the repository root on
``PYTHONPATH``, as ``benchmarks`` is a namespace package)::

    PYTHONPATH=. sb3-ppodice sweep run benchmarks/chain_ablation.yml --out benchmarks/results/chain_ablation --order seed

They are measurement instruments, not part of the package: a zip they save loads with ``PPODICE.load`` as the
plain chain rule.
"""

import torch as th

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.discriminator import DiscBatch


class ChainPolicyKLOnly(PPODICE):
    """The chain rule with its state part left out of the policy's gradient: PPO plus ``lambda`` times the closed-form KL."""

    def _chain_surrogate(self, batch: DiscBatch, ratio: th.Tensor, kl: th.Tensor) -> tuple[float, th.Tensor]:
        divergence, _ = super()._chain_surrogate(batch, ratio, kl)
        return divergence, kl.mean()


class ChainStateOnly(PPODICE):
    """The chain rule with its closed-form KL left out of the policy's gradient: only the state part's, through the ratios."""

    def _chain_surrogate(self, batch: DiscBatch, ratio: th.Tensor, kl: th.Tensor) -> tuple[float, th.Tensor]:
        divergence, surrogate = super()._chain_surrogate(batch, ratio, kl)
        return divergence, surrogate - kl.mean()
