"""
The exact visitation distributions of softmax agents in the discrete two-goal world, and the divergence that
PPODICE's estimator estimates: the reference against which the engine's estimates are calibrated.

With the 9 discrete moves from the start, an agent only ever stands on the lattice of multiples of the step (0.05)
inside the unit square; the positions reached without entering a goal are the states (413). On them, for a policy,
everything the estimator works with is exact:

* ``rho``, the state distribution of the old policy's rollouts: the expected occupancy of an episode from the start
  that ends in a goal or after ``max_steps`` steps, normalised (the rollout's states, which PPODICE also uses as the
  initial states ``s0``);
* ``d_new = (1 - gamma) rho (I - gamma P_new)^-1``, the discounted state distribution of the new policy started from
  ``rho`` in the process PPODICE models: after a goal it continues from the start, and the step limit does not cut
  it (after a truncation ``s'`` is the true next state);
* the estimand, ``KL(d_new pi_new || rho pi_old) = KL(d_new || rho) + E_{s ~ d_new} KL(pi_new(. | s) ||
  pi_old(. | s))`` (the chain rule: the state shift and the policy's own change).

With no update the estimand is not 0 where episodes often hit the step limit: ``rho`` is then not the long-run
distribution of the continuing process. That offset, the estimand at ``pi_new = pi_old`` (:attr:`ExactDivergence.
baseline`), is the approximation of using rollout states as the visitation distribution, which the paper and the
authors share.
"""

from dataclasses import dataclass

import torch as th

from sb3_ppodice.stepsize.batched.policies import Params, Policy
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld
from sb3_ppodice.stepsize.envs import TWO_GOAL_MAX_STEPS
from sb3_ppodice.stepsize.envs.two_goal import START

__all__ = [
    "ExactDivergence",
    "Lattice",
    "episode_occupancy",
    "exact_divergence",
    "exact_divergence_of",
    "lattice",
    "transition_matrices",
    "visitation",
]

_N_MOVES = 9


@dataclass(frozen=True)
class Lattice:
    """
    :param positions: The reachable positions outside the goals, float64 ``(S, 2)`` (as the world computes them on
        the first path that reaches them)
    :param following: The state after each move ``(S, 9)``: the start's index after a move into a goal
    :param terminal: Whether each move enters a goal ``(S, 9)``
    :param start: The start's index
    """

    positions: th.Tensor
    following: th.Tensor
    terminal: th.Tensor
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
    terminal: list[list[bool]] = []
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
        terminal.append([bool(value) for value in step.terminated])
        done += 1
    return Lattice(th.stack(positions), th.tensor(following, dtype=th.int64), th.tensor(terminal), 0)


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


def episode_occupancy(probs: th.Tensor, states: Lattice, max_steps: int) -> th.Tensor:
    """
    :param probs: ``pi(a | s)`` per agent and state, float64 ``(N, S, 9)``
    :return: The expected number of visits of each state in an episode from the start that ends in a goal or after
        ``max_steps`` steps, normalised: the state distribution of the rollouts, ``(N, S)``
    """
    within = transition_matrices(probs * ~states.terminal, states.following)  # a move into a goal ends the episode
    n_agents, n_states, _ = within.shape
    alive = th.zeros((n_agents, 1, n_states), dtype=th.float64)
    alive[:, 0, states.start] = 1.0
    total = th.zeros_like(alive)
    for _ in range(max_steps):
        total += alive
        alive = th.bmm(alive, within)
    return (total / total.sum(dim=2, keepdim=True)).squeeze(1)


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
    :param baseline: ``kl`` with no update, ``KL(d_old pi_old || rho pi_old)``: the rollout-states approximation
    """

    kl: th.Tensor
    state_kl: th.Tensor
    policy_kl: th.Tensor
    rollout_policy_kl: th.Tensor
    baseline: th.Tensor


def _kl_terms(p: th.Tensor, q: th.Tensor) -> th.Tensor:
    """``p log(p / q)`` with ``0 log 0 = 0``"""
    return th.where(p > 0, p * (p.log() - q.log()), th.zeros_like(p))


def exact_divergence(
    policy: Policy, old: Params, new: Params, states: Lattice, gamma: float, max_steps: int = TWO_GOAL_MAX_STEPS
) -> ExactDivergence:
    """
    :param policy: A softmax policy family
    :param old: The agents' parameters before an update ``(N, ...)``
    :param new: After it
    :param states: :func:`lattice` of the world
    :param gamma: The divergence's discount (PPODICE's ``disc_gamma``)
    :param max_steps: The episodes' step limit (the rollouts')
    """
    if not policy.discrete:
        raise ValueError("the exact divergence is implemented for the softmax policy only")
    n_agents = next(iter(old.values())).shape[0]
    observation = states.positions.to(th.float32).expand(n_agents, -1, -1)
    with th.no_grad():  # log-probabilities in float64 from the logits: no probability rounds to 0 in float32
        log_old = th.log_softmax(policy.head(old, policy.inputs(observation)).to(th.float64), dim=-1)
        log_new = th.log_softmax(policy.head(new, policy.inputs(observation)).to(th.float64), dim=-1)
    return exact_divergence_of(log_old, log_new, states, gamma, max_steps)


def exact_divergence_of(
    log_old: th.Tensor, log_new: th.Tensor, states: Lattice, gamma: float, max_steps: int = TWO_GOAL_MAX_STEPS
) -> ExactDivergence:
    """
    :func:`exact_divergence` from any policy's log-probabilities on the lattice (an SB3 policy's, say).

    :param log_old: ``log pi_old(a | s)`` per agent and state, float64 ``(N, S, 9)``
    :param log_new: ``log pi_new(a | s)``, the same shape
    :param states: :func:`lattice` of the world
    :param gamma: The divergence's discount
    :param max_steps: The episodes' step limit
    """
    p_old, p_new = log_old.exp(), log_new.exp()
    rho = episode_occupancy(p_old, states, max_steps)
    d_new = visitation(transition_matrices(p_new, states.following), rho, gamma).clamp_min(0.0)
    d_new = d_new / d_new.sum(dim=1, keepdim=True)
    d_old = visitation(transition_matrices(p_old, states.following), rho, gamma).clamp_min(0.0)
    d_old = d_old / d_old.sum(dim=1, keepdim=True)
    state_kl = _kl_terms(d_new, rho).sum(dim=1)
    per_state = (p_new * (log_new - log_old)).sum(dim=2)
    policy_kl = (d_new * per_state).sum(dim=1)
    rollout_policy_kl = (rho * (p_old * (log_old - log_new)).sum(dim=2)).sum(dim=1)
    # the joint KL over (s, a) in the log domain, term by term (the chain rule is then a check, not a definition)
    joint_q = d_new[..., None] * p_new
    log_ratio = (d_new.log() - rho.log())[..., None] + log_new - log_old
    joint = th.where(joint_q > 0, joint_q * log_ratio, th.zeros_like(joint_q)).sum(dim=(1, 2))
    return ExactDivergence(joint, state_kl, policy_kl, rollout_policy_kl, _kl_terms(d_old, rho).sum(dim=1))
