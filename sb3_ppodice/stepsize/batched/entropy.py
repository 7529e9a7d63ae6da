"""
The study's form of the final entropy on the batched engine: the softmax's exact entropy averaged over every step
of an iteration's episodes, per agent, beside the start state's (which :mod:`~.engine` records at every iteration).
"""

import numpy as np
import torch as th

from sb3_ppodice.common.distributions import categorical_entropy
from sb3_ppodice.stepsize.batched.linear import Steps
from sb3_ppodice.stepsize.batched.policies import Params, Policy
from sb3_ppodice.stepsize.batched.rollout import Episodes

__all__ = ["record_trajectory_entropy", "trajectory_entropy"]

#: Agents per block of :func:`trajectory_entropy`
_ENTROPY_BLOCK = 32


def trajectory_entropy(
    policy: Policy, params: Params, episodes: Episodes, rows: th.Tensor, steps: Steps | None = None
) -> th.Tensor:
    """
    The softmax's exact entropy averaged over every step of an iteration's episodes, per agent (the study's form).

    :param rows: The agents (row indices of ``params`` and ``episodes``) to compute it for
    :param steps: The linear fast path's steps (:func:`~.linear.collect_steps`), which keep the probabilities each
        step was taken with instead of the observations
    :return: float64 ``(len(rows),)``, in nats
    """
    if steps is not None:
        n_agents = episodes.valid.shape[0]
        per_step = th.special.entr(steps.output.to(th.float64)).sum(dim=-1)
        total = th.zeros(n_agents, dtype=th.float64).index_add_(0, steps.agent, per_step)
        count = th.zeros(n_agents, dtype=th.float64).index_add_(0, steps.agent, th.ones_like(per_step))
        return (total / count)[rows]
    values = []
    for block in rows.split(_ENTROPY_BLOCK):  # agents x 50 episodes x 200 steps x 9 moves: bounded memory
        observation = episodes.observation[block]
        flat = observation.reshape(len(block), -1, observation.shape[-1])
        valid = episodes.valid[block].reshape(len(block), -1)
        with th.no_grad():
            logits = policy.head({key: value[block] for key, value in params.items()}, policy.inputs(flat))
            entropy = categorical_entropy(logits.to(th.float64))
        values.append(th.where(valid, entropy, 0.0).sum(dim=1) / valid.sum(dim=1))
    return th.cat(values) if values else th.zeros(0, dtype=th.float64)


def record_trajectory_entropy(
    policy: Policy,
    agents: dict[str, np.ndarray],
    gone: np.ndarray,
    params: Params,
    episodes: Episodes,
    leaving: th.Tensor,
    steps: Steps | None,
) -> None:
    """The trajectory form of the leaving agents' final entropy (softmax panels; not one resumed from an older
    checkpoint, which has not got the column)"""
    if "final_entropy_trajectory" in agents:
        rows = leaving.nonzero().squeeze(1)
        agents["final_entropy_trajectory"][gone] = trajectory_entropy(policy, params, episodes, rows, steps).numpy()
