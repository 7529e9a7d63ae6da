"""The batched step-size engine: dynamics against the gym envs, updates against torch.optim / autograd / REINFORCE,
agent independence bit for bit, determinism, and the exact fast-forward of frozen agents."""

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stepsize_helpers import study_model

from sb3_ppodice.stepsize.batched.engine import PanelConfig, agent_seeds, init_agents, lower_bound, train_panel
from sb3_ppodice.stepsize.batched.linear import collect_steps, linear_gradients
from sb3_ppodice.stepsize.batched.optim import OPTIMIZERS, BatchedOptimizer, torch_kwargs
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.reinforce import reinforce_gradients
from sb3_ppodice.stepsize.batched.rollout import Episodes, collect, draw_noise
from sb3_ppodice.stepsize.batched.world import TileCoder, TwoGoalWorld
from sb3_ppodice.stepsize.envs import TWO_GOAL_DISCRETE_ID, TWO_GOAL_ID, TileCodingWrapper
from sb3_ppodice.stepsize.reinforce import REINFORCE, STUDY_RMSPROP_BETA

POLICIES = [Policy(kind, approximator) for kind in ("softmax", "squashed_gaussian") for approximator in ("linear", "mlp")]


@pytest.mark.parametrize("discrete", [True, False])
def test_world_and_tiles_match_the_gym_envs_step_by_step(discrete):
    env = TileCodingWrapper(gym.make(TWO_GOAL_DISCRETE_ID if discrete else TWO_GOAL_ID))
    world, tiles = TwoGoalWorld(discrete), TileCoder()
    rng = np.random.default_rng(0)
    goals = set()
    for episode in range(30):
        env.reset(seed=episode)
        position = world.reset((1,))
        # biased actions so that both goals and the walls are reached
        bias = rng.uniform(-1, 1, size=2)
        for t in range(500):
            if discrete:
                action = int(rng.integers(9)) if rng.random() < 0.5 else (5 if episode % 2 else 7)
                batched_action = th.tensor([action])
            else:
                action = np.clip(rng.normal(bias, 0.7), -1, 1).astype(np.float32)
                batched_action = th.as_tensor(action)[None]
            features, reward, terminated, truncated, info = env.step(action)
            step = world.step(position, batched_action)
            position = step.position
            raw = env.unwrapped._pos
            assert th.equal(position[0], th.as_tensor(raw)), (episode, t)
            assert step.reward.item() == reward and bool(step.terminated) == terminated
            assert bool(step.far) == (info.get("goal") == "far")
            active = tiles.active(position.to(th.float32))[0].numpy()
            assert np.array_equal(np.sort(active), np.flatnonzero(features)), (episode, t)
            assert truncated == (t + 1 == world.max_steps and not terminated)
            if terminated or truncated:
                goals.add(info.get("goal", "time"))
                break
    assert {"far", "near", "time"} <= goals


@pytest.mark.parametrize("name, beta", [("sgd", None), ("rmsprop", STUDY_RMSPROP_BETA), ("rmsprop", 0.01), ("adam", None)])
def test_batched_optimizers_match_torch_optim_per_agent(name, beta):
    generator = th.Generator().manual_seed(0)
    step_sizes = th.tensor([1e-4, 3e-2, 2.0], dtype=th.float64)
    start = th.randn(3, 4, 5, generator=generator)
    params = {"w": start.clone()}
    batched = BatchedOptimizer(name, step_sizes, params, **({} if beta is None else {"rmsprop_beta": beta}))
    cls, kwargs = OPTIMIZERS[name][0], torch_kwargs(name, **({} if beta is None else {"rmsprop_beta": beta}))
    references = [th.nn.Parameter(start[i].clone()) for i in range(3)]
    optimizers = [cls([references[i]], lr=float(step_sizes[i]), **kwargs) for i in range(3)]
    for _ in range(25):
        grad = th.randn(3, 4, 5, generator=generator)
        batched.step(params, {"w": grad})
        for i in range(3):
            references[i].grad = grad[i].clone()
            optimizers[i].step()
    for i in range(3):
        th.testing.assert_close(params["w"][i], references[i].detach(), rtol=1e-5, atol=1e-7)
    batched.keep([2])
    assert batched.step_sizes.tolist() == [2.0]


def test_rmsprop_is_the_studys_formula_step_by_step():
    """v <- v + beta (g^2 - v) from v = 0, theta <- theta - alpha g / (sqrt(v) + eps): beta 0.05, no bias correction."""
    generator = th.Generator().manual_seed(3)
    alphas = th.tensor([1e-3, 0.5], dtype=th.float64)
    theta = th.randn(2, 6, generator=generator, dtype=th.float64)
    params = {"w": theta.to(th.float32).clone()}
    batched = BatchedOptimizer("rmsprop", alphas, params)
    assert batched.rmsprop_beta == 0.05 and batched.rmsprop_eps == 1e-8
    v = th.zeros_like(theta)
    for _ in range(6):
        g = th.randn(2, 6, generator=generator, dtype=th.float64)
        v = v + 0.05 * (g**2 - v)
        theta = theta - alphas[:, None] * g / (v.sqrt() + 1e-8)
        batched.step(params, {"w": g.to(th.float32)})
        th.testing.assert_close(params["w"].double(), theta, rtol=2e-5, atol=1e-6)
    # the first step is 1 / sqrt(0.05), about 4.47 step sizes, whatever the gradient's size (torch's 0.99: 10)
    one = BatchedOptimizer("rmsprop", th.tensor([1.0], dtype=th.float64), {"w": th.zeros(1, 1)})
    moved = {"w": th.zeros(1, 1)}
    one.step(moved, {"w": th.full((1, 1), 0.3)})
    assert float(-moved["w"]) == pytest.approx(1 / math.sqrt(0.05), rel=1e-5)


def test_lower_bound_by_hand():
    returns = th.tensor([[1.0, 2.0, 3.0, 6.0], [5.0, 5.0, 5.0, 5.0]], dtype=th.float64)
    sd = math.sqrt(((1 - 3) ** 2 + (2 - 3) ** 2 + 0 + (6 - 3) ** 2) / 3)
    assert lower_bound(returns).tolist() == pytest.approx([3 - 3 * sd / 2, 5.0])


@pytest.mark.parametrize("policy", [POLICIES[0], POLICIES[2], Policy("softmax", "linear", baseline=True)], ids=str)
def test_linear_closed_form_gradient_equals_autograd(policy):
    params, generators = init_agents(policy, agent_seeds(3, 4))
    # move away from the near-uniform start so that the gradient is not trivially small
    params = {
        key: value + 0.3 * th.randn(value.shape, generator=th.Generator().manual_seed(1)) for key, value in params.items()
    }
    world = TwoGoalWorld(policy.discrete)
    noise = draw_noise(policy, generators, 6, world.max_steps)
    steps = collect_steps(policy, world, params, noise)
    dense = collect(policy, world, params, noise)
    assert th.equal(steps.episodes.reward, dense.reward) and th.equal(steps.episodes.valid, dense.valid)
    closed = linear_gradients(policy, params, steps)
    autograd = reinforce_gradients(policy, params, dense)
    for key in params:
        th.testing.assert_close(closed[key], autograd[key], rtol=1e-4, atol=1e-5)
    assert any(float(value.abs().max()) > 1e-2 for value in closed.values())


def _sb3_reinforce(policy: Policy, optimizer: str, learning_rate: float, n_episodes: int) -> REINFORCE:
    env = gym.make(TWO_GOAL_DISCRETE_ID if policy.discrete else TWO_GOAL_ID)
    if policy.approximator == "linear":
        env = TileCodingWrapper(env)
        policy_kwargs = {"net_arch": []}
    else:
        policy_kwargs = {"net_arch": [32, 32], "activation_fn": th.nn.ReLU}
    return REINFORCE(
        "MlpPolicy" if policy.discrete else "SquashedMlpPolicy",
        env,
        learning_rate=learning_rate,
        n_episodes=n_episodes,
        optimizer=optimizer,
        use_baseline=policy.baseline,
        policy_kwargs=policy_kwargs,
        seed=0,
    )


def _sb3_to_batched(model: REINFORCE, policy: Policy) -> dict[str, th.Tensor]:
    sb3 = model.policy
    layers = {"pi_": [*[m for m in sb3.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)], sb3.action_net]}
    if policy.baseline:
        layers["vf_"] = [*[m for m in sb3.mlp_extractor.value_net if isinstance(m, th.nn.Linear)], sb3.value_net]
    params = {}
    for prefix, linears in layers.items():
        for index, linear in enumerate(linears):
            params[f"{prefix}w{index}"] = linear.weight.detach().T.clone()[None]
            params[f"{prefix}b{index}"] = linear.bias.detach().clone()[None]
    if not policy.discrete:
        params["log_std"] = sb3.log_std.detach().clone()[None]
    return params


def _buffer_to_episodes(model: REINFORCE, policy: Policy, n_episodes: int, max_steps: int) -> Episodes:
    buffer = model.rollout_buffer
    obs = th.as_tensor(buffer.observations[:, 0])
    actions = th.as_tensor(buffer.actions[:, 0])
    if policy.discrete:
        actions = actions[:, 0].long()
    rewards = th.as_tensor(buffer.rewards[:, 0], dtype=th.float64)
    starts = [*np.flatnonzero(buffer.episode_starts[:, 0] > 0.5).tolist(), len(rewards)]
    assert len(starts) == n_episodes + 1
    observation = th.zeros((1, n_episodes, max_steps, 2))
    taken = (
        th.zeros((1, n_episodes, max_steps), dtype=th.int64) if policy.discrete else th.zeros((1, n_episodes, max_steps, 2))
    )
    reward = th.zeros((1, n_episodes, max_steps), dtype=th.float64)
    valid = th.zeros((1, n_episodes, max_steps), dtype=th.bool)
    env = model.get_env().envs[0]
    for e, (begin, end) in enumerate(itertools.pairwise(starts)):
        length = end - begin
        if policy.approximator == "linear":  # recover positions from the features: replay the recorded actions
            observation[0, e, :length] = _replay_positions(env, actions[begin:end], policy)
        else:
            observation[0, e, :length] = obs[begin:end]
        if policy.discrete:
            taken[0, e, :length] = actions[begin:end]
        else:
            taken[0, e, :length] = th.atanh(actions[begin:end].clamp(-1 + 1e-6, 1 - 1e-6))
        reward[0, e, :length] = rewards[begin:end]
        valid[0, e, :length] = True
    return Episodes(observation, taken, reward, valid, th.zeros((1, n_episodes), dtype=th.bool))


def _replay_positions(env: gym.Env, actions: th.Tensor, policy: Policy) -> th.Tensor:
    world = TwoGoalWorld(policy.discrete)
    position = world.reset((1,))
    out = []
    for action in actions:
        out.append(position[0].to(th.float32))
        position = world.step(position, action[None]).position
    return th.stack(out)


@pytest.mark.parametrize(
    "policy, optimizer, learning_rate",
    [
        (Policy("softmax", "linear"), "sgd", 0.05),
        (Policy("softmax", "mlp"), "adam", 0.01),
        (Policy("squashed_gaussian", "linear", baseline=True), "rmsprop", 0.01),
        (Policy("squashed_gaussian", "mlp"), "sgd", 0.02),
    ],
    ids=str,
)
def test_one_update_equals_sb3_reinforce(policy, optimizer, learning_rate):
    n_episodes = 3
    model = _sb3_reinforce(policy, optimizer, learning_rate, n_episodes)
    params = _sb3_to_batched(model, policy)
    _, callback = model._setup_learn(total_timesteps=10**6, callback=None)
    model.collect_rollouts(model.get_env(), callback, model.rollout_buffer, 1)
    episodes = _buffer_to_episodes(model, policy, n_episodes, TwoGoalWorld(policy.discrete).max_steps)
    if policy.approximator == "linear":  # check the replayed observations give SB3's features
        coder = TileCoder()
        feats = th.as_tensor(model.rollout_buffer.observations[:, 0])
        flat = episodes.observation[episodes.valid]
        assert all(
            np.array_equal(np.sort(coder.active(flat[i : i + 1])[0].numpy()), np.flatnonzero(feats[i].numpy()))
            for i in range(len(flat))
        )
    model.train()
    grads = reinforce_gradients(policy, params, episodes)
    batched = BatchedOptimizer(optimizer, th.tensor([learning_rate], dtype=th.float64), params)
    batched.step(params, grads)
    after = _sb3_to_batched(model, policy)
    for key in params:
        th.testing.assert_close(params[key], after[key], rtol=1e-4, atol=2e-6, msg=key)
    moved = max(
        float((after[key] - _sb3_to_batched(_sb3_reinforce(policy, optimizer, learning_rate, 1), policy)[key]).abs().max())
        for key in after
    )
    assert moved > 1e-4


def _panel(policy: Policy, optimizer: str, agents: list[int], **kwargs) -> PanelConfig:
    step_sizes = np.geomspace(1e-3, 3e3, 8)
    seeds = agent_seeds(11, 8)
    settings = {"n_episodes": 4, "max_iterations": 6, "threshold": 5.0, **kwargs}
    return PanelConfig(
        policy, optimizer, tuple(float(step_sizes[i]) for i in agents), tuple(seeds[i] for i in agents), **settings
    )


def _by_seed(result, config):
    rows = {}
    for j, seed in enumerate(config.seeds):
        rows[seed] = (
            {key: values[j] for key, values in result.agents.items()},
            {key: values[:, j] for key, values in result.curves.items()},
        )
    return rows


@pytest.mark.parametrize(
    "policy, algorithm",
    [(policy, "reinforce") for policy in POLICIES]
    + [
        (Policy("softmax", approximator, baseline=True), algorithm)
        for approximator in ("linear", "mlp")
        for algorithm in ("ppo", "ppodice")
    ],
    ids=str,
)
def test_agents_are_independent_bit_for_bit(policy, algorithm):
    iterations = 6 if algorithm == "reinforce" else 3
    small = _panel(policy, "adam", [1, 4, 6], algorithm=algorithm, max_iterations=iterations)
    large = _panel(policy, "adam", [7, 4, 0, 1, 5, 3, 6, 2], algorithm=algorithm, max_iterations=iterations)
    a, b = _by_seed(train_panel(small), small), _by_seed(train_panel(large), large)
    for seed, (agent, curves) in a.items():
        other_agent, other_curves = b[seed]
        for key, value in agent.items():
            assert np.array_equal(value, other_agent[key], equal_nan=True), (key, value, other_agent[key])
        for key, value in curves.items():
            assert np.array_equal(value, other_curves[key], equal_nan=True), key


def test_same_seed_same_results_and_results_vary():
    config = _panel(Policy("softmax", "linear"), "sgd", list(range(8)))
    first, second = train_panel(config), train_panel(config)
    for key in first.agents:
        assert np.array_equal(first.agents[key], second.agents[key], equal_nan=True)
    assert np.array_equal(first.curves["return"], second.curves["return"], equal_nan=True)
    assert len(set(first.agents["final_return"].round(6))) > 2


@pytest.mark.parametrize("optimizer", ["sgd", "rmsprop"])
def test_frozen_fast_forward_is_exact(optimizer):
    policy = Policy("softmax", "linear")
    fast = _panel(policy, optimizer, list(range(8)), max_iterations=40)
    slow = _panel(policy, optimizer, list(range(8)), max_iterations=40, fast_forward=False)
    a, b = train_panel(fast), train_panel(slow)
    assert a.agents["frozen_at"].max() > 0 and a.agent_steps < b.agent_steps  # some agent was fast-forwarded
    for key in a.agents:
        if key != "frozen_at":
            assert np.array_equal(a.agents[key], b.agents[key], equal_nan=True), key
    for key in a.curves:
        assert np.array_equal(a.curves[key], b.curves[key], equal_nan=True), key
    assert a.agent_steps + a.agent_steps_skipped == b.agent_steps


def test_initial_entropy_is_near_uniform():
    for policy in POLICIES:
        params, _ = init_agents(policy, agent_seeds(0, 3))
        entropy = policy.entropy(params, th.tensor([[0.5, 0.1]] * 3))
        assert th.all(entropy > 0.9 * policy.max_entropy) and th.all(entropy <= policy.max_entropy + 1e-9), policy


def test_tile_cells_match_the_wrapper_at_and_around_every_step():
    coder = TileCoder()
    wrapper = TileCodingWrapper(gym.make(TWO_GOAL_ID))
    edges = np.concatenate([coder.edges[0].numpy(), coder.edges[1].numpy()]).astype(np.float32)
    around = np.concatenate([np.nextafter(edges, np.float32(-1)), edges, np.nextafter(edges, np.float32(2))])
    around = around[(around >= 0) & (around <= 1)]
    rng = np.random.default_rng(0)
    points = np.concatenate(
        [
            np.stack([around, rng.permutation(around)], axis=1),
            rng.uniform(0, 1, (3000, 2)),
            rng.integers(0, 21, (500, 2)) * 0.05,
            [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
        ]
    ).astype(np.float32)
    ours = np.sort(coder.active(th.as_tensor(points)).numpy(), axis=1)
    theirs = np.sort(np.stack([wrapper.active_tiles(point) for point in points]), axis=1)
    assert np.array_equal(ours, theirs)
    assert coder.n_cells == 49 * 49


def _sb3_ppo(policy: Policy, optimizer: str, learning_rate: float, n_steps: int, ent_coef: float = 0.0):
    from stable_baselines3 import PPO

    return study_model(PPO, policy, optimizer, learning_rate, n_steps, ent_coef=ent_coef)


@pytest.mark.parametrize(
    "policy, optimizer, learning_rate, ent_coef",
    [
        (Policy("softmax", "linear", baseline=True), "adam", 0.003, 0.0),
        (Policy("softmax", "mlp", baseline=True), "sgd", 0.05, 0.0),
        (Policy("softmax", "linear", baseline=True), "rmsprop", 0.003, 0.1),
        (Policy("softmax", "mlp", baseline=True), "adam", 0.003, 0.01),
    ],
    ids=str,
)
def test_one_ppo_iteration_equals_sb3_ppo(policy, optimizer, learning_rate, ent_coef):
    """Our episodes, fed to SB3's rollout buffer with SB3's own values, log-probs and truncation bootstrap; SB3's
    minibatch shuffles replayed; then SB3's PPO.train and our update must land on the same parameters."""
    from sb3_ppodice.stepsize.batched.ppo import PPOSettings, ppo_update
    from sb3_ppodice.stepsize.batched.rollout import collect

    world = TwoGoalWorld(policy.discrete)
    n_episodes = 4
    probe = _sb3_ppo(policy, optimizer, learning_rate, 64, ent_coef)
    params = _sb3_to_batched(probe, policy)
    generator = th.Generator().manual_seed(5)
    noise = th.rand((1, n_episodes, world.max_steps, 1), generator=generator)
    episodes = collect(policy, world, params, noise)
    length = int(episodes.valid.sum())
    model = _sb3_ppo(policy, optimizer, learning_rate, length, ent_coef)
    model.policy.load_state_dict(probe.policy.state_dict())
    buffer = model.rollout_buffer
    coder = TileCoder()
    with th.no_grad():
        for e in range(n_episodes):
            steps = int(episodes.valid[0, e].sum())
            for t in range(steps):
                obs = episodes.observation[0, e, t]
                if policy.approximator == "linear":
                    features = th.zeros(coder.n_features)
                    features[coder.active(obs[None])[0]] = 1.0
                    obs = features
                obs_tensor = obs[None]
                action = episodes.taken[0, e, t].reshape(1, 1)
                value, log_prob, _ = model.policy.evaluate_actions(obs_tensor, action.flatten())
                reward = float(episodes.reward[0, e, t])
                if t == steps - 1 and not bool(episodes.terminated[0, e]):  # SB3's bootstrap at a truncation
                    final = episodes.final_observation[0, e]
                    if policy.approximator == "linear":
                        features = th.zeros(coder.n_features)
                        features[coder.active(final[None])[0]] = 1.0
                        final = features
                    reward += float(model.policy.predict_values(final[None])[0, 0])
                buffer.add(obs_tensor.numpy(), action.numpy(), np.array([reward]), np.array([t == 0]), value, log_prob)
        buffer.compute_returns_and_advantage(last_values=th.zeros(1, 1), dones=np.array([True]))
    np.random.seed(7)
    orders = [th.as_tensor(np.random.permutation(length))[None] for _ in range(10)]
    np.random.seed(7)
    model.train()
    optim = BatchedOptimizer(optimizer, th.tensor([learning_rate], dtype=th.float64), params)
    before = {key: value.clone() for key, value in params.items()}
    without_bonus = {key: value.clone() for key, value in params.items()}
    ppo_update(policy, params, optim, episodes, [generator], PPOSettings(ent_coef=ent_coef), orders=orders)
    after = _sb3_to_batched(model, policy)
    for key in params:
        th.testing.assert_close(params[key], after[key], rtol=1e-3, atol=1e-5, msg=key)
    assert max(float((params[key] - before[key]).abs().max()) for key in params) > 1e-3
    if ent_coef:  # the bonus moved the update (so the match above is not the bonus-free one by accident)
        plain = BatchedOptimizer(optimizer, th.tensor([learning_rate], dtype=th.float64), without_bonus)
        ppo_update(policy, without_bonus, plain, episodes, [generator], PPOSettings(), orders=orders)
        assert max(float((without_bonus[key] - params[key]).abs().max()) for key in params) > 1e-4
