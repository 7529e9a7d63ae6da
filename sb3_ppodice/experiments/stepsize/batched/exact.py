"""
The exact visitation distributions of softmax agents in the discrete two-goal world, and the divergence that
PPODICE's estimator estimates: the reference against which the engine's estimates are calibrated.

With the 9 discrete moves from the start, an agent only ever stands on the lattice of multiples of the step (0.05)
inside the unit square; the positions reached without entering a goal are the states (a few hundred). Entering a
goal ends the episode and the process continues from the start, as PPODICE models it (:mod:`~.dice`). On these
states the transition matrix of a policy is exact, and so are

* ``rho``, the long-run distribution of the old policy's process (the frequency of each state in its episodes, what
  the rollout's states sample; PPODICE uses them as the initial states ``s0``);
* ``d_new = (1 - gamma) rho (I - gamma P_new)^-1``, the discounted state distribution of the new policy started from
  ``rho``, which the Donsker-Varadhan estimate compares with the rollout's state-action distribution
  ``rho(s) pi_old(a | s)``;
* ``KL(d_new pi_new || rho pi_old) = KL(d_new || rho) + E_{s ~ d_new} KL(pi_new(. | s) || pi_old(. | s))`` (the chain
  rule): the state shift and the policy's own change.

The world's 200-step limit is left out: truncated episodes sample the early states of an episode more often than the
limitless process does, so where agents often hit the limit the reference is only approximate (PPODICE's estimator
makes the same approximation: after a truncation, ``s'`` is the true next state).
"""

from dataclasses import dataclass

import torch as th

from sb3_ppodice.common.envs.two_goal import START
from sb3_ppodice.experiments.stepsize.batched.policies import Params, Policy
from sb3_ppodice.experiments.stepsize.batched.world import TwoGoalWorld

__all__ = ["ExactDivergence", "Lattice", "exact_divergence", "lattice", "stationary", "transition_matrices", "visitation"]

_N_MOVES = 9


@dataclass(frozen=True)
class Lattice:
    """
    :param positions: The reachable positions outside the goals, float64 ``(S, 2)`` (as the world computes them on
        the first path that reaches them)
    :param following: The state after each move ``(S, 9)``: the start's index after a move into a goal
    :param start: The start's index
    """

    positions: th.Tensor
    following: th.Tensor
    start: int


def lattice(world: TwoGoalWorld) -> Lattice:
    """:return: Every state the discrete world can reach from the start (breadth first)"""
    if not world.discrete:
        raise ValueError("the lattice exists for the discrete world only")

    def key(position: th.Tensor) -> tuple[int, int]:
        return round(float(position[0]) / world.step_size), round(float(position[1]) / world.step_size)

    start = th.tensor(START, dtype=th.float64)
    index = {key(start): 0}
    positions = [start]
    following: list[list[int]] = []
    moves = th.arange(_N_MOVES)
    done = 0
    while done < len(positions):
        step = world.step(positions[done].expand(_N_MOVES, 2), moves)
        row = []
        for move in range(_N_MOVES):
            if bool(step.terminated[move]):
                row.append(0)
                continue
            k = key(step.position[move])
            if k not in index:
                index[k] = len(positions)
                positions.append(step.position[move].clone())
            row.append(index[k])
        following.append(row)
        done += 1
    return Lattice(th.stack(positions), th.tensor(following, dtype=th.int64), 0)


def transition_matrices(probs: th.Tensor, following: th.Tensor) -> th.Tensor:
    """
    :param probs: ``pi(a | s)`` per agent and state, float64 ``(N, S, 9)``
    :param following: :attr:`Lattice.following`
    :return: ``P[s, s']`` per agent ``(N, S, S)``
    """
    n_agents, n_states, _ = probs.shape
    matrix = th.zeros((n_agents, n_states, n_states), dtype=th.float64)
    matrix.scatter_add_(2, following.expand(n_agents, -1, -1), probs)
    return matrix


def stationary(matrix: th.Tensor) -> th.Tensor:
    """:return: The distribution ``rho`` with ``rho P = rho`` per agent ``(N, S)`` (the process restarts after a goal,
    so the chain of the reachable states has one recurrent class that contains the start)"""
    n_agents, n_states, _ = matrix.shape
    system = matrix.transpose(1, 2) - th.eye(n_states, dtype=th.float64)
    system = th.cat([system, th.ones((n_agents, 1, n_states), dtype=th.float64)], dim=1)
    target = th.zeros((n_agents, n_states + 1, 1), dtype=th.float64)
    target[:, -1] = 1.0
    rho = th.linalg.lstsq(system, target).solution.squeeze(-1)
    return rho.clamp_min(0.0) / rho.clamp_min(0.0).sum(dim=1, keepdim=True)


def visitation(matrix: th.Tensor, initial: th.Tensor, gamma: float) -> th.Tensor:
    """:return: ``(1 - gamma) initial (I - gamma P)^-1`` per agent ``(N, S)``"""
    n_states = matrix.shape[1]
    system = th.eye(n_states, dtype=th.float64) - gamma * matrix
    return th.linalg.solve(system.transpose(1, 2), (1.0 - gamma) * initial)


@dataclass(frozen=True)
class ExactDivergence:
    """
    Per agent, float64 ``(N,)``.

    :param kl: ``KL(d_new pi_new || rho pi_old)``
    :param state_kl: ``KL(d_new || rho)``
    :param policy_kl: ``E_{s ~ d_new} KL(pi_new(. | s) || pi_old(. | s))``
    :param rollout_policy_kl: ``E_{s ~ rho} KL(pi_old(. | s) || pi_new(. | s))``, what PPO's ``approx_kl`` estimates
    """

    kl: th.Tensor
    state_kl: th.Tensor
    policy_kl: th.Tensor
    rollout_policy_kl: th.Tensor


def _kl_terms(p: th.Tensor, q: th.Tensor) -> th.Tensor:
    """``p log(p / q)`` with ``0 log 0 = 0``"""
    return th.where(p > 0, p * (p.log() - q.log()), th.zeros_like(p))


def exact_divergence(policy: Policy, old: Params, new: Params, states: Lattice, gamma: float) -> ExactDivergence:
    """
    :param policy: A softmax policy family
    :param old: The agents' parameters before an update ``(N, ...)``
    :param new: After it
    :param states: :func:`lattice` of the world
    :param gamma: The divergence's discount (PPODICE's ``disc_gamma``)
    """
    if not policy.discrete:
        raise ValueError("the exact divergence is implemented for the softmax policy only")
    n_agents = next(iter(old.values())).shape[0]
    observation = states.positions.to(th.float32).expand(n_agents, -1, -1)
    with th.no_grad():
        p_old = policy.output(old, policy.inputs(observation)).to(th.float64)
        p_new = policy.output(new, policy.inputs(observation)).to(th.float64)
    rho = stationary(transition_matrices(p_old, states.following))
    d_new = visitation(transition_matrices(p_new, states.following), rho, gamma).clamp_min(0.0)
    d_new = d_new / d_new.sum(dim=1, keepdim=True)
    state_kl = _kl_terms(d_new, rho).sum(dim=1)
    per_state = _kl_terms(p_new, p_old).sum(dim=2)
    policy_kl = (d_new * per_state).sum(dim=1)
    rollout_policy_kl = (rho * _kl_terms(p_old, p_new).sum(dim=2)).sum(dim=1)
    joint = _kl_terms(d_new[..., None] * p_new, rho[..., None] * p_old).sum(dim=(1, 2))
    return ExactDivergence(joint, state_kl, policy_kl, rollout_policy_kl)
