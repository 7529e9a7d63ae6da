"""PPODICE on the batched step-size engine, with the joint estimate and the chain rule: one agent's update against
``sb3_ppodice.PPODICE.train`` on the same episodes, a fixed lambda of 0 against the engine's PPO bit for bit, the
agents' independence bit for bit, and the divergence estimate against its definition."""

import math

import numpy as np
import pytest
import torch as th
from stepsize_helpers import study_model

from sb3_ppodice import PPODICE
from sb3_ppodice.stepsize.batched.chain import ChainRegularizer, regularizer_for
from sb3_ppodice.stepsize.batched.dice import (
    DiceSettings,
    DiceState,
    next_observations,
)
from sb3_ppodice.stepsize.batched.engine import agent_seeds, init_agents
from sb3_ppodice.stepsize.batched.optim import BatchedOptimizer
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.ppo import PPOSettings, ppo_update
from sb3_ppodice.stepsize.batched.rollout import Episodes, collect, draw_noise
from sb3_ppodice.stepsize.batched.world import TileCoder, TwoGoalWorld
from sb3_ppodice.stepsize.envs.two_goal import START


def _ppodice(policy: Policy, optimizer: str, learning_rate: float, n_steps: int, hidden: tuple[int, ...], **dice):
    # The engine's budget has no fan-in rule: its linear discriminator reads a tile coding with n_tilings of its features
    # on, which the rule (it counts a layer's inputs) would take for a dense input of full width; see DiceSettings.
    arch, rule = list(hidden), {"disc_fan_in_reference": None}
    return study_model(PPODICE, policy, optimizer, learning_rate, n_steps, disc_gamma=0.99, disc_net_arch=arch, **rule, **dice)


def _policy_params(model, policy: Policy) -> dict[str, th.Tensor]:
    sb3 = model.policy
    layers = {
        "pi_": [*[m for m in sb3.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)], sb3.action_net],
        "vf_": [*[m for m in sb3.mlp_extractor.value_net if isinstance(m, th.nn.Linear)], sb3.value_net],
    }
    params = {}
    for prefix, linears in layers.items():
        for index, linear in enumerate(linears):
            params[f"{prefix}w{index}"] = linear.weight.detach().T.clone()[None]
            params[f"{prefix}b{index}"] = linear.bias.detach().clone()[None]
    return params


def _disc_params(model) -> dict[str, th.Tensor]:
    params = {}
    for index, linear in enumerate(model.discriminator.linears):
        params[f"w{index}"] = linear.weight.detach().T.clone()[None]
        params[f"b{index}"] = linear.bias.detach().clone()[None]
    return params


def _features(coder: TileCoder, obs: th.Tensor) -> th.Tensor:
    features = th.zeros(coder.n_features)
    features[coder.active(obs[None])[0]] = 1.0
    return features


def _fill_buffer(model, policy: Policy, episodes: Episodes) -> None:
    """Our episodes in PPODICE's buffer, with its values, log-probs, truncation bootstrap and true next states."""
    buffer = model.rollout_buffer
    coder = TileCoder()

    def seen(obs: th.Tensor) -> th.Tensor:
        return _features(coder, obs) if policy.approximator == "linear" else obs

    with th.no_grad():
        for e in range(episodes.valid.shape[1]):
            steps = int(episodes.valid[0, e].sum())
            for t in range(steps):
                obs_tensor = seen(episodes.observation[0, e, t])[None]
                action = episodes.taken[0, e, t].reshape(1, 1)
                value, log_prob, _ = model.policy.evaluate_actions(obs_tensor, action.flatten())
                reward = float(episodes.reward[0, e, t])
                if t == steps - 1 and not bool(episodes.terminated[0, e]):  # the step limit: SB3's bootstrap
                    final = seen(episodes.final_observation[0, e])[None]
                    reward += float(model.policy.predict_values(final)[0, 0])
                    buffer.add_truncation(0, final.numpy()[0])
                buffer.add(obs_tensor.numpy(), action.numpy(), np.array([reward]), np.array([t == 0]), value, log_prob)
        start = seen(th.tensor(START, dtype=th.float64).to(th.float32))[None]
        buffer.set_last_observation(start.numpy())  # the env resets after the last episode
        buffer.compute_returns_and_advantage(last_values=th.zeros(1, 1), dones=np.array([True]))


def _episodes(policy: Policy, params, n_episodes: int, seed: int) -> Episodes:
    world = TwoGoalWorld(policy.discrete)
    noise = th.rand((1, n_episodes, world.max_steps, 1), generator=th.Generator().manual_seed(seed))
    return collect(policy, world, params, noise)


@pytest.mark.parametrize(
    "policy, hidden, optimizer, learning_rate, dice",
    [
        (Policy("softmax", "linear", baseline=True), (), "adam", 0.003, {}),
        (Policy("softmax", "mlp", baseline=True), (32, 32), "sgd", 0.05, {}),
        (Policy("softmax", "mlp", baseline=True), (32, 32), "sgd", 0.05, {"dice_lambda": 2.0, "n_disc_steps": 3}),
        (Policy("softmax", "linear", baseline=True), (16,), "rmsprop", 0.003, {"dice_lambda": 5.0}),
        (Policy("softmax", "linear", baseline=True), (16,), "adam", 0.003, {"dice_lambda": 0.5, "n_disc_steps": 3}),
        (Policy("softmax", "linear", baseline=True), (), "adam", 0.003, {"divergence_estimator": "chain"}),
        (Policy("softmax", "mlp", baseline=True), (32, 32), "sgd", 0.05, {"divergence_estimator": "chain"}),
        (
            Policy("softmax", "linear", baseline=True),
            (16,),
            "adam",
            0.003,
            {"divergence_estimator": "chain", "dice_lambda": 2.0, "n_disc_steps": 3},
        ),
        (
            Policy("softmax", "linear", baseline=True),
            (16,),
            "adam",
            0.003,
            {"divergence_estimator": "chain", "dice_lambda": 5.0},
        ),
    ],
    ids=str,
)
def test_one_iteration_equals_ppodice_train(policy, hidden, optimizer, learning_rate, dice):
    """Our episodes in PPODICE's buffer; SB3's minibatch shuffles replayed; PPODICE.train and our update must land on
    the same policy, the same discriminator and the same next lambda, and log the same health numbers.

    Adam and RMSprop on the 2 x 32 ReLU policy amplify rounding differences (a unit's kink crossed on one side and
    not the other) past any useful tolerance over 90 steps, so that network is checked under SGD, where the two
    updates agree to 1e-8; Adam and RMSprop are checked on the linear policy. The discriminator's Adam does the same
    to a 2 x 32 discriminator with K = 3 (one unit's kink crossed moves its weights by a whole step), so K = 3 runs
    on one hidden layer of 16."""
    n_episodes = 4
    probe = _ppodice(policy, optimizer, learning_rate, 64, hidden, **dice)
    params = _policy_params(probe, policy)
    episodes = _episodes(policy, params, n_episodes, seed=5)
    length = int(episodes.valid.sum())
    model = _ppodice(policy, optimizer, learning_rate, length, hidden, **dice)
    model.policy.load_state_dict(probe.policy.state_dict())
    _fill_buffer(model, policy, episodes)
    disc = _disc_params(model)
    recycle = th.Generator()
    recycle.set_state(model._recycle_generator.get_state())
    settings = DiceSettings(gamma=0.99, hidden=hidden, **dice)
    state = DiceState(disc, BatchedOptimizer("adam", th.zeros(1, dtype=th.float64), disc), th.tensor([0.0]), [recycle])
    state.lam.fill_(model.target_lambda if settings.dice_lambda == "target" else float(settings.dice_lambda))
    np.random.seed(7)
    orders = [th.as_tensor(np.random.permutation(length))[None] for _ in range(10)]
    np.random.seed(7)
    model.train()
    logged = model.logger.name_to_value

    optim = BatchedOptimizer(optimizer, th.tensor([learning_rate], dtype=th.float64), params)
    plain = {key: value.clone() for key, value in params.items()}
    regularizer = regularizer_for(policy, state, settings, n_epochs=10, batch_size=64)
    assert isinstance(regularizer, ChainRegularizer) == (settings.divergence_estimator == "chain")
    log = ppo_update(policy, params, optim, episodes, [th.Generator()], PPOSettings(), orders, regularizer)
    assert log is not None
    for key, value in _policy_params(model, policy).items():
        th.testing.assert_close(params[key], value, rtol=1e-3, atol=1e-5, msg=key)
    for key, value in _disc_params(model).items():
        th.testing.assert_close(state.disc[key], value, rtol=1e-3, atol=1e-5, msg=f"discriminator {key}")
    expected_lambda = model.target_lambda if settings.dice_lambda == "target" else float(settings.dice_lambda)
    assert float(state.lam[0]) == pytest.approx(expected_lambda)
    assert float(log.heldout[0]) == pytest.approx(logged["train/divergence_heldout"], rel=1e-4, abs=1e-6)
    assert float(log.divergence[0]) == pytest.approx(logged["train/divergence"], rel=1e-3, abs=1e-6)
    assert float(log.minibatch_divergence[0]) == pytest.approx(logged["train/divergence_minibatch"], rel=1e-3, abs=1e-6)
    assert float(log.lam[0]) == pytest.approx(logged["train/dice_lambda"])
    if settings.divergence_estimator == "chain":  # the two parts of the chain rule's estimate after the update
        assert float(log.policy_kl[0]) == pytest.approx(logged["train/policy_kl"], rel=1e-3, abs=1e-7)
        state_part = float(log.divergence[0] - log.policy_kl[0])
        assert state_part == pytest.approx(logged["train/divergence_state"], rel=1e-3, abs=1e-6)
        assert float(log.policy_kl[0]) > 1e-6  # the policy moved
    else:
        assert math.isnan(float(log.policy_kl[0]))
    if hidden:
        assert float(log.active[0]) == pytest.approx(logged["train/disc_active_fraction"])
        assert float(log.recycled[0]) == logged["train/disc_recycled"]
    else:
        assert math.isnan(float(log.active[0])) and math.isnan(logged["train/disc_active_fraction"])
    # the regulariser moved the update: PPO's own update lands elsewhere
    ppo_params = plain
    ppo_update(
        policy,
        ppo_params,
        BatchedOptimizer(optimizer, optim.step_sizes.clone(), plain),
        episodes,
        [th.Generator()],
        PPOSettings(),
        orders,
    )
    moved = max(float((ppo_params[key] - params[key]).abs().max()) for key in params)
    assert moved > 1e-5


def _three_agents(
    policy: Policy, dice_lambda: float | str, panel_seed: int = 3, n_episodes: int = 3, estimator: str = "joint"
):
    seeds = agent_seeds(panel_seed, 3)
    params, generators = init_agents(policy, seeds)
    world = TwoGoalWorld(policy.discrete)
    noise = draw_noise(policy, generators, n_episodes, world.max_steps)
    episodes = collect(policy, world, params, noise)
    settings = DiceSettings(dice_lambda=dice_lambda, divergence_estimator=estimator)
    state = DiceState.start(policy, settings, seeds)
    optim = BatchedOptimizer("adam", th.tensor([1e-3, 3e-2, 1.0], dtype=th.float64), params)
    return params, generators, episodes, settings, state, optim


@pytest.mark.parametrize("estimator", ["joint", "chain"])
@pytest.mark.parametrize("approximator", ["linear", "mlp"])
def test_fixed_zero_lambda_is_the_engines_ppo_bit_for_bit(approximator, estimator):
    policy = Policy("softmax", approximator, baseline=True)
    params, generators, episodes, settings, state, optim = _three_agents(policy, 0.0, estimator=estimator)
    twin = {key: value.clone() for key, value in params.items()}
    twin_optim = BatchedOptimizer("adam", optim.step_sizes.clone(), twin)
    twin_generators = [th.Generator().manual_seed(0) for _ in generators]
    for mine, theirs in zip(generators, twin_generators):
        theirs.set_state(mine.get_state())
    before = {key: value.clone() for key, value in state.disc.items()}
    log = ppo_update(
        policy, params, optim, episodes, generators, PPOSettings(), None, regularizer_for(policy, state, settings, 10, 64)
    )
    ppo_update(policy, twin, twin_optim, episodes, twin_generators, PPOSettings())
    for key in params:
        assert th.equal(params[key], twin[key]), key
    assert log is not None and th.isfinite(log.divergence).all()
    assert max(float((state.disc[key] - before[key]).abs().max()) for key in before) > 1e-4  # the monitor trained


@pytest.mark.parametrize(
    "approximator, panel_seed, estimator",
    [("linear", 3, "joint"), ("mlp", 5, "joint"), ("linear", 3, "chain"), ("mlp", 5, "chain")],
)
def test_agents_are_independent_bit_for_bit(approximator, panel_seed, estimator):
    """Each agent updated alone lands exactly where it lands in the batch: policy, discriminator, lambda, logs. One
    agent has at most 1,024 steps and another more, so the batch's packed width (2,048) is not the lone agent's."""
    policy = Policy("softmax", approximator, baseline=True)
    params, generators, episodes, settings, state, optim = _three_agents(policy, 4.0, panel_seed, 7, estimator)
    lengths = episodes.valid.sum(dim=(1, 2))
    assert int(lengths.min()) <= 1024 < int(lengths.max())
    states = [g.get_state() for g in generators]
    alone = []
    for agent in range(3):
        rows = th.tensor([agent])
        one = {key: value[rows].clone() for key, value in params.items()}
        gen = th.Generator()
        gen.set_state(states[agent])
        one_state = DiceState.start(policy, settings, [agent_seeds(panel_seed, 3)[agent]])
        one_optim = BatchedOptimizer("adam", optim.step_sizes[rows].clone(), one)
        log = ppo_update(
            policy,
            one,
            one_optim,
            episodes.select(rows),
            [gen],
            PPOSettings(),
            None,
            regularizer_for(policy, one_state, settings, 10, 64),
        )
        alone.append((one, one_state, log))
    log = ppo_update(
        policy, params, optim, episodes, generators, PPOSettings(), None, regularizer_for(policy, state, settings, 10, 64)
    )
    assert log is not None
    for agent, (one, one_state, one_log) in enumerate(alone):
        for key in params:
            assert th.equal(params[key][agent], one[key][0]), (agent, key)
        for key in state.disc:
            assert th.equal(state.disc[key][agent], one_state.disc[key][0]), (agent, "disc", key)
        assert th.equal(state.lam[agent], one_state.lam[0])
        assert one_log is not None
        for name in ("heldout", "divergence", "recycled", "minibatch_divergence", "policy_kl"):
            mine, theirs = getattr(log, name)[agent], getattr(one_log, name)[0]
            th.testing.assert_close(mine, theirs, rtol=0, atol=0, equal_nan=True, msg=f"{agent} {name}")
        assert math.isnan(float(log.policy_kl[agent])) == (estimator == "joint")


def test_next_observations_follow_the_episode_ends():
    """Within an episode the next step's observation; after a goal the start; after the step limit the true next."""
    policy = Policy("softmax", "mlp")
    world = TwoGoalWorld(True, max_steps=30)
    params, generators = init_agents(policy, agent_seeds(0, 2))
    episodes = collect(policy, world, params, draw_noise(policy, generators, 6, world.max_steps))
    following = next_observations(episodes)
    start = th.tensor(START, dtype=th.float64).to(th.float32)
    for agent in range(2):
        for e in range(6):
            steps = int(episodes.valid[agent, e].sum())
            assert th.equal(following[agent, e, : steps - 1], episodes.observation[agent, e, 1:steps])
            end = start if bool(episodes.terminated[agent, e]) else episodes.final_observation[agent, e]
            assert th.equal(following[agent, e, steps - 1], end)
    assert (~episodes.terminated).any()  # the 30-step limit cut some episodes


def test_divergence_estimate_by_hand():
    """The masked estimate equals the Donsker-Varadhan formula on each agent's valid rows, computed directly."""
    from sb3_ppodice.ppodice.divergences import kl_dv_estimate
    from sb3_ppodice.stepsize.batched.dice import masked_estimate

    generator = th.Generator().manual_seed(0)
    g0, g, g_next = (th.randn((3, 7), generator=generator) for _ in range(3))
    count = th.tensor([7, 4, 1])
    mask = th.arange(7)[None, :] < count[:, None]
    estimate, w = masked_estimate(g0, g, g_next, mask, count.to(th.float32), 0.9)
    for agent in range(3):
        n = int(count[agent])
        expected = kl_dv_estimate(g0[agent, :n], g[agent, :n], g_next[agent, :n], 0.9)
        assert float(estimate[agent]) == pytest.approx(float(expected), rel=1e-6, abs=1e-6)
        assert float(w[agent].sum()) == pytest.approx(1.0, rel=1e-6)
        assert th.all(w[agent, n:] == 0)
