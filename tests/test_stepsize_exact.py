"""The exact visitation distributions of the discrete two-goal world: the lattice against the world's own steps, the
long-run distribution against a simulation of the process, the discounted visitation against its defining
equation, and the divergence's chain rule and zero."""

import math

import pytest
import torch as th

from sb3_ppodice.common.envs.two_goal import START
from sb3_ppodice.experiments.stepsize.batched.engine import agent_seeds, init_agents
from sb3_ppodice.experiments.stepsize.batched.exact import (
    exact_divergence,
    lattice,
    stationary,
    transition_matrices,
    visitation,
)
from sb3_ppodice.experiments.stepsize.batched.policies import Policy, categorical_draw
from sb3_ppodice.experiments.stepsize.batched.world import TwoGoalWorld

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


def test_the_long_run_distribution_matches_a_simulation():
    """2,000 copies of the process (goals restart it, no step limit) run 600 steps; their state frequencies over the
    last 400 match rho within a total variation of 0.02."""
    policy = Policy("softmax", "mlp")
    params = _drifting(policy, 1)
    with th.no_grad():
        probs = policy.output(params, policy.inputs(STATES.positions.to(th.float32)[None]))[0].to(th.float64)
    rho = stationary(transition_matrices(probs[None], STATES.following))[0]
    generator = th.Generator().manual_seed(0)
    state = th.zeros(2000, dtype=th.int64)
    counts = th.zeros(len(STATES.positions), dtype=th.float64)
    for t in range(600):
        move = categorical_draw(probs[state].to(th.float32), th.rand((2000, 1), generator=generator))
        state = STATES.following[state, move]
        if t >= 200:
            counts += th.bincount(state, minlength=len(counts)).to(th.float64)
    frequency = counts / counts.sum()
    assert 0.5 * float((frequency - rho).abs().sum()) < 0.02
    assert float((rho @ transition_matrices(probs[None], STATES.following)[0] - rho).abs().max()) < 1e-12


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
def test_divergence_zero_chain_rule_and_growth(approximator):
    policy = Policy("softmax", approximator)
    old = _drifting(policy, 3)
    same = exact_divergence(policy, old, old, STATES, 0.99)
    assert float(same.kl.abs().max()) < 1e-9 and float(same.policy_kl.abs().max()) == 0.0  # lstsq: rho to ~1e-12
    generator = th.Generator().manual_seed(3)
    noise = {key: th.randn(value.shape, generator=generator) for key, value in old.items()}
    sizes = []
    for scale in (0.01, 0.1):
        new = {key: value + scale * noise[key] for key, value in old.items()}
        exact = exact_divergence(policy, old, new, STATES, 0.99)
        assert th.allclose(exact.kl, exact.state_kl + exact.policy_kl, atol=1e-10)  # the chain rule
        assert (exact.state_kl >= -1e-12).all() and (exact.policy_kl > 0).all()
        sizes.append(exact.kl)
    # a small change: the divergence grows with its square (10x the step, about 100x the divergence)
    ratio = sizes[1] / sizes[0]
    assert ((ratio > 30) & (ratio < 300)).all(), ratio
    assert math.isfinite(float(sizes[1].max()))
