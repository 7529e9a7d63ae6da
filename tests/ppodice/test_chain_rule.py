"""divergence_estimator="chain": the visitation KL split by the chain rule into a state part (a state-only
discriminator, its next-state term weighted by the probability ratio) and the policy's own KL per state, in closed form."""

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution, make_proba_distribution
from stable_baselines3.common.envs import IdentityEnv, IdentityEnvBox, IdentityEnvMultiBinary, IdentityEnvMultiDiscrete

from stable_baselines3.common.callbacks import CallbackList

from model_zip_helpers import saved_before
from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice import chain as chain_module
from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer
from sb3_ppodice.ppodice.discriminator import DiscBatch, Discriminator
from sb3_ppodice.ppodice.divergences import kl_dv_estimate
from sb3_ppodice.ppodice.policy_kl import distribution_params, policy_kl

SMALL = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")


def _gaussian(space: spaces.Box, mean: th.Tensor, log_std: th.Tensor, **kwargs):
    dist = make_proba_distribution(space, **kwargs)
    return dist.proba_distribution(mean, log_std)


def test_gaussian_kl_is_the_closed_form() -> None:
    """KL(N(m1, s1) || N(m0, s0)) = log(s0 / s1) + (s1^2 + (m1 - m0)^2) / (2 s0^2) - 1/2, summed over dimensions."""
    space = spaces.Box(-1, 1, (2,))
    new = _gaussian(space, th.tensor([[0.3, -1.0]]), th.log(th.tensor([0.5, 2.0])))
    old = _gaussian(space, th.tensor([[0.0, 1.0]]), th.log(th.tensor([1.0, 1.0])))
    expected = sum(
        math.log(s0 / s1) + (s1**2 + (m1 - m0) ** 2) / (2 * s0**2) - 0.5
        for m1, s1, m0, s0 in [(0.3, 0.5, 0.0, 1.0), (-1.0, 2.0, 1.0, 1.0)]
    )
    got = policy_kl(new, distribution_params(old))
    assert got.shape == (1,) and got.item() == pytest.approx(expected, rel=1e-6)
    assert policy_kl(old, distribution_params(old)).item() == pytest.approx(0.0, abs=1e-7)


def test_squashed_gaussian_kl_is_its_gaussians() -> None:
    """tanh is a bijection: the squashed policy's KL is the KL of the Gaussian under it."""
    new = SquashedDiagGaussianDistribution(1).proba_distribution(th.tensor([[0.4]]), th.tensor([-0.5]))
    old = SquashedDiagGaussianDistribution(1).proba_distribution(th.tensor([[-0.2]]), th.tensor([0.1]))
    s1, s0 = math.exp(-0.5), math.exp(0.1)
    expected = math.log(s0 / s1) + (s1**2 + 0.6**2) / (2 * s0**2) - 0.5
    assert policy_kl(new, distribution_params(old)).item() == pytest.approx(expected, rel=1e-6)


def test_categorical_families_kl_is_the_sum_by_hand() -> None:
    def by_hand(p: list[float], q: list[float]) -> float:
        return sum(a * math.log(a / b) for a, b in zip(p, q))

    p, q = [0.7, 0.2, 0.1], [0.2, 0.5, 0.3]
    cat = make_proba_distribution(spaces.Discrete(3))
    new, old = cat.proba_distribution(th.log(th.tensor([p]))), make_proba_distribution(spaces.Discrete(3))
    old = old.proba_distribution(th.log(th.tensor([q])))
    assert policy_kl(new, distribution_params(old)).item() == pytest.approx(by_hand(p, q), rel=1e-6)

    multi = make_proba_distribution(spaces.MultiDiscrete([3, 2]))
    new = multi.proba_distribution(th.log(th.tensor([[*p, 0.9, 0.1]])))
    old = make_proba_distribution(spaces.MultiDiscrete([3, 2])).proba_distribution(th.log(th.tensor([[*q, 0.5, 0.5]])))
    expected = by_hand(p, q) + by_hand([0.9, 0.1], [0.5, 0.5])
    assert policy_kl(new, distribution_params(old)).item() == pytest.approx(expected, rel=1e-6)

    bern = make_proba_distribution(spaces.MultiBinary(2))
    logit = lambda x: math.log(x / (1 - x))  # noqa: E731
    new = bern.proba_distribution(th.tensor([[logit(0.8), logit(0.3)]]))
    old = make_proba_distribution(spaces.MultiBinary(2)).proba_distribution(th.tensor([[logit(0.5), logit(0.6)]]))
    expected = by_hand([0.8, 0.2], [0.5, 0.5]) + by_hand([0.3, 0.7], [0.6, 0.4])
    assert policy_kl(new, distribution_params(old)).item() == pytest.approx(expected, rel=1e-6)


def _state_batch(seed: int, n: int = 40) -> tuple[DiscBatch, Discriminator]:
    gen = th.Generator().manual_seed(seed)
    disc = Discriminator(spaces.Box(-5, 5, (3,)), spaces.Box(-1, 1, (2,)), net_arch=[16, 16], state_only=True)
    obs = th.randn(3 * n, 3, generator=gen)
    weight = th.exp(0.3 * th.randn(n, generator=gen))
    return DiscBatch(obs, th.zeros(3 * n, 0), n, n, weight), disc


def test_the_weighted_residual_and_its_gradients_match_autograd() -> None:
    """D = (1 - gamma) mean g(s0) - log mean exp(g(s) - gamma w g(s')): dD/dw and dD/dg as autograd gives them."""
    batch, disc = _state_batch(0)
    trainer = DiscriminatorTrainer(disc, 1e-3, "kl", 0.9, ortho_coef=0.0, max_grad_norm=1e9)
    est = trainer.estimate(batch, need_rep_grad=False)
    g = disc(batch.obs, batch.rep).detach()
    w = batch.next_weight.clone().requires_grad_(True)
    ref = kl_dv_estimate(g[:40], g[40:80], w * g[80:], 0.9)
    (d_w,) = th.autograd.grad(ref, w)
    assert float(est.estimate) == pytest.approx(float(ref.detach()), rel=1e-5)
    assert th.allclose(est.d_next_weight, d_w, atol=1e-7)
    # with every weight 1 it is the unweighted estimate on the same outputs
    ones = batch._replace(next_weight=th.ones(40))
    assert float(trainer.estimate(ones, need_rep_grad=False).estimate) == pytest.approx(
        float(kl_dv_estimate(g[:40], g[40:80], g[80:], 0.9)), rel=1e-5
    )


def test_fast_and_autograd_steps_agree_on_a_weighted_state_batch() -> None:
    batch, disc_a = _state_batch(1)
    _, disc_b = _state_batch(1)
    disc_b.load_state_dict(disc_a.state_dict())
    fast = DiscriminatorTrainer(disc_a, 1e-3, "kl", 0.99, ortho_coef=1e-4, max_grad_norm=0.5)
    slow = DiscriminatorTrainer(disc_b, 1e-3, "kl", 0.99, ortho_coef=1e-4, max_grad_norm=0.5, use_fast_path=False)
    assert fast.fast and not slow.fast
    assert fast.train_steps(batch, 3) == pytest.approx(slow.train_steps(batch, 3), rel=1e-5)
    for a, b in zip(disc_a.parameters(), disc_b.parameters()):
        assert th.allclose(a, b, atol=1e-6)
    # the weight matters: a batch without it trains to other weights
    _, disc_c = _state_batch(1)
    disc_c.load_state_dict(disc_b.state_dict())
    other = DiscriminatorTrainer(disc_c, 1e-3, "kl", 0.99, ortho_coef=1e-4, max_grad_norm=0.5)
    other.train_steps(batch._replace(next_weight=None), 3)
    assert any(not th.allclose(a, c, atol=1e-6) for a, c in zip(disc_a.parameters(), disc_c.parameters()))


def test_the_state_discriminator_reads_no_action() -> None:
    disc = Discriminator(spaces.Box(-5, 5, (3,)), spaces.Discrete(4), net_arch=[8], state_only=True)
    assert disc.rep_dim == 0 and not disc.q_head and disc.linears[0].in_features == 3
    model = PPODICE("MlpPolicy", "CartPole-v1", divergence_estimator="chain", **SMALL)
    assert model.discriminator.linears[0].in_features == 4  # CartPole's 4 observations, no action columns


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_the_policy_term_has_the_gradient_of_the_estimate(env_id: str) -> None:
    """
    The regulariser's term on a minibatch has the gradient in theta of D(theta) = D_state(w(theta)) + mean KL(theta),
    recomputed here with autograd from the discriminator's outputs at the same psi.
    """
    model = PPODICE("MlpPolicy", env_id, divergence_estimator="chain", dice_lambda=1.0, **SMALL).learn(128)
    with th.no_grad():  # move the policy away from the rollout's, so that the ratios and the KL are not trivial
        for p in model.policy.parameters():
            p.add_(0.05 * th.randn(p.shape, generator=th.Generator().manual_seed(3)))
    model._store_old_distribution()
    with th.no_grad():
        for p in model.policy.parameters():
            p.add_(0.05 * th.randn(p.shape, generator=th.Generator().manual_seed(4)))
    data = next(model.rollout_buffer.get(32))
    actions = data.actions.long().flatten() if env_id == "CartPole-v1" else data.actions
    out = model._evaluate_with_distribution(data.observations, actions)
    ratio = th.exp(out.log_prob - data.old_log_prob)  # as PPO's update computes it
    batch, kl = model._chain_minibatch(data, ratio, out.distribution)
    estimate, surrogate = model._chain_surrogate(batch, ratio, kl)
    params = [p for p in model.policy.parameters() if p.requires_grad]
    grads = th.autograd.grad(surrogate, params, retain_graph=True, allow_unused=True)

    g = model.disc_trainer.outputs(batch.obs, batch.rep)
    n0, n = batch.n0, batch.n
    reference = kl_dv_estimate(g[:n0], g[n0 : n0 + n], ratio * g[n0 + n :], model.dice_gamma) + kl.mean()
    ref_grads = th.autograd.grad(reference, params, allow_unused=True)
    assert estimate == pytest.approx(float(reference.detach()), rel=1e-5)
    assert float(kl.mean()) > 1e-6  # the policy moved: the test can tell a missing term
    for a, b in zip(grads, ref_grads):
        if b is None:
            assert a is None or th.count_nonzero(a) == 0
            continue
        assert th.allclose(a, b, atol=1e-6, rtol=1e-4)


class _Spy(PPODICE):
    """Records, at each health check (before the update's first step), the largest |KL| and |log ratio| on the rollout."""

    seen: list[tuple[float, float]]

    def _check_discriminator_health(self) -> None:
        obs, actions, old_log_prob = self._rollout_tensors()
        with th.no_grad():
            dist = self.policy.get_distribution(obs)
            kl = policy_kl(dist, self.rollout_buffer.old_distribution)
            log_ratio = dist.log_prob(actions) - old_log_prob
        self.seen.append((float(kl.abs().max()), float(log_ratio.abs().max())))
        super()._check_discriminator_health()


def test_before_the_update_the_policy_kl_is_zero_and_the_parts_are_logged() -> None:
    """theta = theta_old when the health check runs: the KL is 0 and every ratio 1 (the health batch's weights)."""
    model = _Spy("MlpPolicy", "Pendulum-v1", divergence_estimator="chain", **SMALL, _init_setup_model=False)
    model.seen = []
    model._setup_model()
    model.learn(192)
    assert len(model.seen) == 3
    for kl, log_ratio in model.seen:
        assert kl < 1e-6 and log_ratio < 1e-5
    logged = model.logger.name_to_value
    assert logged["train/divergence"] == pytest.approx(logged["train/divergence_state"] + logged["train/policy_kl"])
    assert logged["train/policy_kl"] > 1e-6  # after an update the policy has moved


def test_the_stored_distribution_follows_the_minibatch_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """
    At theta_old every permuted minibatch's stored parameters are its own rows' (KL 0 on each row), also when the
    rollout is passed through the policy in chunks, the last one shorter (SB3 rebuilds its distribution object in
    place at each pass: a chunk kept for later would hold the last chunk's parameters).
    """
    monkeypatch.setattr(chain_module, "POLICY_PASS_CHUNK", 24)  # 64 rows: chunks of 24, 24 and 16
    model = PPODICE("MlpPolicy", "Pendulum-v1", divergence_estimator="chain", **SMALL).learn(64)
    callback = CallbackList([])
    callback.init_callback(model)
    model.rollout_buffer.reset()
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)  # theta == theta_old
    model._store_old_distribution()
    with th.no_grad():
        full = distribution_params(model.policy.get_distribution(model._rollout_tensors()[0]))
        assert th.equal(model.rollout_buffer.old_distribution, full)
        for data in model.rollout_buffer.get(16):
            kl = policy_kl(model.policy.get_distribution(data.observations), data.old_distribution)
            assert kl.shape == (16,) and float(kl.abs().max()) < 1e-6
    assert model._chain_rollout_divergence() == pytest.approx(model._last_state_divergence, abs=1e-6)  # KL part 0


@pytest.mark.parametrize(
    "make_env",
    [
        lambda: IdentityEnv(dim=3, ep_length=20),
        lambda: IdentityEnvMultiDiscrete(dim=3, ep_length=20),
        lambda: IdentityEnvMultiBinary(dim=3, ep_length=20),
        lambda: IdentityEnvBox(ep_length=20),
    ],
    ids=["discrete", "multidiscrete", "multibinary", "box"],
)
def test_every_action_space_trains_with_it(make_env) -> None:
    model = PPODICE("MlpPolicy", make_env(), divergence_estimator="chain", dice_lambda=1.0, **SMALL).learn(128)
    logged = model.logger.name_to_value
    assert np.isfinite(logged["train/divergence"]) and np.isfinite(logged["train/policy_kl"])
    assert logged["train/regularizer_loss"] != 0.0


def test_it_is_saved_and_trains_on_after_loading(tmp_path) -> None:
    model = PPODICE("MlpPolicy", "Pendulum-v1", divergence_estimator="chain", **SMALL).learn(128)
    model.save(tmp_path / "m.zip")
    loaded = PPODICE.load(tmp_path / "m.zip", env=model.get_env())
    assert loaded.divergence_estimator == "chain" and loaded.discriminator.state_only
    for a, b in zip(model.discriminator.parameters(), loaded.discriminator.parameters()):
        assert th.equal(a, b)
    loaded.learn(64)
    assert np.isfinite(loaded.logger.name_to_value["train/policy_kl"])


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        ({}, "joint"),  # the default, the paper's
        ({"divergence_estimator": "auto"}, "chain"),  # divergence="kl", disc_action_scale="none"
        ({"divergence_estimator": "auto", "divergence": "chi2"}, "joint"),  # no chain rule for the chi^2
        ({"divergence_estimator": "auto", "disc_action_scale": "policy_std"}, "joint"),  # a discriminator reading actions
    ],
)
def test_auto_takes_the_chain_rule_where_it_applies(kwargs: dict, expected: str) -> None:
    model = PPODICE("MlpPolicy", "Pendulum-v1", **kwargs, **SMALL)
    assert model.divergence_estimator == expected
    assert model.discriminator.state_only == (expected == "chain")


def test_a_zip_saved_before_the_chain_rule_keeps_the_joint_estimate(tmp_path) -> None:
    model = PPODICE("MlpPolicy", "Pendulum-v1", divergence_estimator="joint", **SMALL).learn(64)
    model.save(tmp_path / "m.zip")
    saved_before(tmp_path / "m.zip", tmp_path / "old.zip", without=("divergence_estimator",))
    loaded = PPODICE.load(tmp_path / "old.zip", env=model.get_env())
    assert loaded.divergence_estimator == "joint" and not loaded.discriminator.state_only
    for a, b in zip(model.discriminator.parameters(), loaded.discriminator.parameters(), strict=True):
        assert th.equal(a, b)
    loaded.learn(64)
    # a zip saved with "auto" keeps the chain rule it resolved to
    PPODICE("MlpPolicy", "Pendulum-v1", divergence_estimator="auto", **SMALL).save(tmp_path / "new.zip")
    assert PPODICE.load(tmp_path / "new.zip").divergence_estimator == "chain"
    # "auto" passed to load (rl-zoo3 passes the entry's keys when it trains on) keeps what each zip was trained with
    for name, estimator in (("m.zip", "joint"), ("old.zip", "joint"), ("new.zip", "chain")):
        again = PPODICE.load(tmp_path / name, env=model.get_env(), divergence_estimator="auto")
        assert again.divergence_estimator == estimator and again.discriminator.state_only == (estimator == "chain")
        again.learn(64)


def test_bad_combinations_are_refused_by_name() -> None:
    with pytest.raises(
        ValueError, match=r"divergence_estimator='both' is not supported: use one of \('auto', 'joint', 'chain'\)"
    ):
        PPODICE("MlpPolicy", "Pendulum-v1", divergence_estimator="both")
    with pytest.raises(ValueError, match=r"divergence_estimator='chain' needs divergence='kl', got divergence='chi2'"):
        PPODICE("MlpPolicy", "Pendulum-v1", divergence_estimator="chain", divergence="chi2")
    with pytest.raises(ValueError, match=r"disc_action_scale='policy_std' is for divergence_estimator='joint'"):
        PPODICE("MlpPolicy", "Pendulum-v1", divergence_estimator="chain", disc_action_scale="policy_std")
