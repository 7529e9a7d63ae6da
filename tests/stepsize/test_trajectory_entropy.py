"""
The study's form of the entropy on the batched engine (averaged over every step of an iteration's episodes, beside
the start state's). Oracles: a step-by-step recomputation with the policy's own ``entropy``, the linear fast path
against the dense rollout of the same noise, and the uniform policy's ``log 9``.
"""

import math

import numpy as np
import pytest
import torch as th
from stepsize_helpers import tiny_config

from sb3_ppodice.stepsize.batched.engine import init_agents, train_panel
from sb3_ppodice.stepsize.batched.entropy import trajectory_entropy
from sb3_ppodice.stepsize.batched.linear import collect_steps
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.rollout import collect, draw_noise
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld


def _episodes(policy: Policy, n_agents: int = 3, n_episodes: int = 2):
    params, generators = init_agents(policy, tuple(range(11, 11 + n_agents)))
    for value in params.values():  # away from the initial weights, so that states differ in entropy
        value.add_(0.3 * th.randn(value.shape, generator=th.Generator().manual_seed(7)))
    world = TwoGoalWorld(discrete=True)
    noise = draw_noise(policy, generators, n_episodes, world.max_steps)
    return params, world, noise, collect(policy, world, params, noise)


@pytest.mark.parametrize("approximator", ["linear", "mlp"])
def test_the_mean_over_steps_recomputed_step_by_step(approximator: str) -> None:
    policy = Policy("softmax", approximator, baseline=True)
    params, _, _, episodes = _episodes(policy)
    rows = th.tensor([2, 0])
    got = trajectory_entropy(policy, params, episodes, rows)
    for slot, agent in enumerate(rows.tolist()):
        one = {key: value[agent : agent + 1] for key, value in params.items()}
        valid = episodes.valid[agent].reshape(-1)
        states = episodes.observation[agent].reshape(-1, 2)[valid]
        each = [float(policy.entropy(one, state[None, :])[0]) for state in states]
        assert len(each) > 2 and np.std(each) > 1e-3  # states differ: a mean over them is not the start state's
        assert float(got[slot]) == pytest.approx(np.mean(each), rel=1e-6)  # float32 network: batched vs one state


def test_the_linear_fast_path_equals_the_dense_rollout() -> None:
    policy = Policy("softmax", "linear")
    params, world, noise, episodes = _episodes(policy)
    steps = collect_steps(policy, world, params, noise)
    assert th.equal(steps.episodes.valid, episodes.valid)  # the same episodes
    rows = th.arange(3)
    dense = trajectory_entropy(policy, params, episodes, rows)
    fast = trajectory_entropy(policy, params, steps.episodes, rows, steps)  # the probabilities it acted with (float32)
    np.testing.assert_allclose(fast.numpy(), dense.numpy(), rtol=1e-5)


@pytest.mark.parametrize("algorithm", ["reinforce", "ppo"])
def test_a_panel_records_it_and_the_uniform_policy_has_log_9(algorithm: str) -> None:
    policy = Policy("softmax", "linear", baseline=algorithm == "ppo")
    # a one-iteration panel records its agents before any update: the tiles' near-zero initial weights, a policy
    # within 1e-5 nats of the uniform one at every state
    result = train_panel(tiny_config(policy, "sgd", max_iterations=1, algorithm=algorithm))
    np.testing.assert_allclose(result.agents["final_entropy_trajectory"], math.log(9), atol=1e-5)
    assert (result.agents["final_entropy_trajectory"] < math.log(9)).all()
    moved = train_panel(tiny_config(policy, "sgd", max_iterations=6, algorithm=algorithm))
    trajectory, start = moved.agents["final_entropy_trajectory"], moved.agents["final_entropy"]
    finite = ~moved.agents["diverged"]
    assert np.isfinite(trajectory[finite]).all() and (trajectory[finite] <= math.log(9) + 1e-9).all()
    assert not np.allclose(trajectory[finite], start[finite])  # the two forms differ once the policy has moved


def test_the_gaussian_has_no_trajectory_form() -> None:
    result = train_panel(tiny_config(Policy("squashed_gaussian", "linear"), "sgd", max_iterations=2))
    assert "final_entropy_trajectory" not in result.agents
