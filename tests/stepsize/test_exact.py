"""The exact visitation distributions of the discrete two-goal world: the lattice against the world's own steps, the
rollouts' state distribution against simulated episodes, the discounted visitation against its defining equation,
and the divergence's chain rule, its value with no update and its growth."""

import math

import pytest
import torch as th

from sb3_ppodice.stepsize.batched.engine import agent_seeds, init_agents
from sb3_ppodice.stepsize.batched.exact import (
    episode_occupancy,
    exact_divergence,
    lattice,
    transition_matrices,
    visitation,
)
from sb3_ppodice.stepsize.batched.policies import Policy, categorical_draw
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld
from sb3_ppodice.stepsize.envs.two_goal import START

WORLD = TwoGoalWorld(True)
STATES = lattice(WORLD)


def _drifting(policy: Policy, n_agents: int) -> dict[str, th.Tensor]:
    """Agents that move up or right with probability 0.3 each (and any other way with 0.4 / 7): short episodes"""
    params, _ = init_agents(policy, agent_seeds(1, n_agents))
    probs = th.full((9,), 0.4 / 7)
    probs[1] = probs[3] = 0.3
    head = max(int(key[4:]) for key in params if key.startswith("pi_b"))
    params[f"pi_b{head}"] = probs.log().expand(n_agents, -1).clone()
    return params


def test_the_lattice_is_closed_under_the_worlds_steps():
    positions = STATES.positions
    assert th.equal(positions[STATES.start], th.tensor(START, dtype=th.float64))
    step = WORLD.step(positions[:, None, :].expand(-1, 9, -1), th.arange(9).expand(len(positions), -1))
    landed = positions[STATES.following]
    inside = ~step.terminated
    assert th.allclose(landed[inside], step.position[inside], atol=1e-9)  # the same lattice point
    assert (STATES.following[step.terminated] == STATES.start).all()  # a goal restarts the process
    assert 300 < len(positions) <= 21 * 21


@pytest.mark.parametrize("drifting", [True, False], ids=["short-episodes", "near-uniform"])
def test_the_rollouts_state_distribution_matches_simulated_episodes(drifting):
    """3,000 episodes from the start (a goal or the 200-step limit ends them): their state frequencies match rho
    within a total variation of 0.02."""
    policy = Policy("softmax", "mlp")
    params = _drifting(policy, 1) if drifting else init_agents(policy, agent_seeds(4, 1))[0]
    with th.no_grad():
        probs = policy.output(params, policy.inputs(STATES.positions.to(th.float32)[None]))[0].to(th.float64)
    rho = episode_occupancy(probs[None], STATES, WORLD.max_steps)[0]
    generator = th.Generator().manual_seed(0)
    state = th.full((3000,), STATES.start, dtype=th.int64)
    alive = th.ones(3000, dtype=th.bool)
    counts = th.zeros(len(STATES.positions), dtype=th.float64)
    for _ in range(WORLD.max_steps):
        counts += th.bincount(state[alive], minlength=len(counts)).to(th.float64)
        move = categorical_draw(probs[state].to(th.float32), th.rand((3000, 1), generator=generator))
        alive &= ~STATES.terminal[state, move]
        state = STATES.following[state, move]
    frequency = counts / counts.sum()
    assert 0.5 * float((frequency - rho).abs().sum()) < 0.02
    assert drifting == bool(alive.float().mean() < 0.01)  # the drifting agent's episodes end in a goal


def test_the_discounted_visitation_solves_its_equation():
    policy = Policy("softmax", "linear")
    params, _ = init_agents(policy, agent_seeds(2, 2))
    with th.no_grad():
        probs = policy.output(params, policy.inputs(STATES.positions.to(th.float32).expand(2, -1, -1))).to(th.float64)
    matrix = transition_matrices(probs, STATES.following)
    initial = th.zeros((2, len(STATES.positions)), dtype=th.float64)
    initial[:, STATES.start] = 1.0
    d = visitation(matrix, initial, 0.9)
    expected = 0.1 * initial + 0.9 * th.einsum("ns,nst->nt", d, matrix)
    assert th.allclose(d, expected, atol=1e-12) and th.allclose(d.sum(dim=1), th.ones(2, dtype=th.float64))


@pytest.mark.parametrize("approximator", ["linear", "mlp"])
def test_divergence_baseline_chain_rule_and_growth(approximator):
    policy = Policy("softmax", approximator)
    old = _drifting(policy, 3)
    same = exact_divergence(policy, old, old, STATES, 0.99)
    # no update: the estimand is its baseline, near 0 where episodes end in a goal long before the step limit
    assert th.allclose(same.kl, same.baseline, atol=1e-12) and float(same.policy_kl.abs().max()) == 0.0
    assert float(same.baseline.max()) < 1e-3
    uniform = init_agents(policy, agent_seeds(4, 2))[0]
    offset = exact_divergence(policy, uniform, uniform, STATES, 0.99).baseline
    assert (offset > 10 * same.baseline.max()).all()  # near-uniform agents hit the limit: rho is not the long run
    generator = th.Generator().manual_seed(3)
    noise = {key: th.randn(value.shape, generator=generator) for key, value in old.items()}
    sizes = []
    for scale in (0.01, 0.1):
        new = {key: value + scale * noise[key] for key, value in old.items()}
        exact = exact_divergence(policy, old, new, STATES, 0.99)
        assert th.allclose(exact.kl, exact.state_kl + exact.policy_kl, atol=1e-10)  # the chain rule
        assert (exact.state_kl >= -1e-12).all() and (exact.policy_kl > 0).all()
        sizes.append(exact.kl - exact.baseline)
    # a small change: the divergence grows with its square (10x the step, about 100x the divergence)
    ratio = sizes[1] / sizes[0]
    assert ((ratio > 30) & (ratio < 300)).all(), ratio
    assert math.isfinite(float(sizes[1].max()))
