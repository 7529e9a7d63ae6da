"""disc_action_scale="policy_std": the discriminator reads Box actions divided by the rollout policy's standard
deviation, fixed within an update, in every batch it sees and in the regulariser's draws."""

import pytest
import torch as th

from sb3_ppodice import PPODICE

SMALL = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")


def _trained(**kwargs) -> PPODICE:
    return PPODICE("MlpPolicy", "Pendulum-v1", disc_action_scale="policy_std", **SMALL, **kwargs).learn(128)


def test_the_divisor_is_the_policys_standard_deviation() -> None:
    # a state-independent Gaussian: the divisor is exp(log_std) as it was when the last update began
    model = PPODICE("MlpPolicy", "Pendulum-v1", disc_action_scale="policy_std", **SMALL, policy_kwargs={"log_std_init": -1.5})
    model.learn(64)
    model._set_disc_action_scale()  # the divisor of a next update, from the policy as it is now
    assert th.allclose(model._disc_action_std, th.exp(model.policy.log_std.detach()), rtol=0, atol=1e-7)
    assert model._disc_action_std.item() < 0.3  # not 1: the test can tell a divisor from none


def test_the_rollout_batch_reads_the_scaled_actions() -> None:
    model = _trained()
    batch = model._rollout_batch(th.Generator().manual_seed(0))
    actions = th.as_tensor(model.rollout_buffer.actions).reshape(-1, 1).float()
    assert th.allclose(batch.rep[batch.n0 : batch.n0 + batch.n], actions / model._disc_action_std)
    plain = PPODICE("MlpPolicy", "Pendulum-v1", **SMALL).learn(128)
    assert plain._disc_action_std is None
    plain_batch = plain._rollout_batch(th.Generator().manual_seed(0))
    assert th.equal(
        plain_batch.rep[plain_batch.n0 : plain_batch.n0 + plain_batch.n], th.as_tensor(plain.rollout_buffer.actions).float()
    )


def test_the_draws_are_scaled_and_keep_their_graph() -> None:
    """a' = mu + sigma * eps, divided by the fixed divisor: the same noise, and the gradient to theta kept."""
    model = _trained()
    obs = th.randn(6, 3)
    scaled = model._sample(obs, th.Generator().manual_seed(1))
    std, model._disc_action_std = model._disc_action_std, None
    plain = model._sample(obs, th.Generator().manual_seed(1))
    assert th.allclose(scaled.rep, plain.rep / std)
    assert scaled.rep.requires_grad
    (grad,) = th.autograd.grad(scaled.rep.sum(), model.policy.log_std)
    (plain_grad,) = th.autograd.grad(plain.rep.sum(), model.policy.log_std)
    assert th.allclose(grad, plain_grad / std)


def test_other_action_spaces_ignore_it_and_the_setting_is_saved(tmp_path) -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", disc_action_scale="policy_std", **SMALL).learn(64)
    assert model._disc_action_std is None
    _trained().save(tmp_path / "m.zip")
    loaded = PPODICE.load(tmp_path / "m.zip")
    assert loaded.disc_action_scale == "policy_std" and loaded._disc_action_std is None  # set again per update


def test_a_bad_value_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"disc_action_scale='std' is not supported: use one of \('none', 'policy_std'\)"):
        PPODICE("MlpPolicy", "Pendulum-v1", disc_action_scale="std")


def test_every_minibatch_the_discriminator_trains_on_is_scaled() -> None:
    """
    In each minibatch of the update (the default rollout mode, where a0 comes from PPO's own pass): the rollout's
    actions are the buffer's divided by the divisor, and a0 and a' are draws of the policy at that moment divided by
    it, so ``rep - mu(s) / std`` is standard normal; unscaled, it would sit far off (std 0.05 here).
    """
    model = PPODICE(
        "MlpPolicy",
        "Pendulum-v1",
        disc_action_scale="policy_std",
        **{**SMALL, "n_epochs": 1},
        policy_kwargs={"log_std_init": -3.0},
    )
    seen = []
    train_steps = model.disc_trainer.train_steps

    def capture(batch, n_steps):
        with th.no_grad():
            mean = model.policy.get_distribution(batch.obs).distribution.loc
        seen.append((batch, mean, model._disc_action_std.clone()))
        return train_steps(batch, n_steps)

    model.disc_trainer.train_steps = capture
    model.learn(64)
    assert len(seen) == 2  # 64 steps, minibatches of 32, one epoch
    actions = th.as_tensor(model.rollout_buffer.actions).reshape(-1, 1).float()
    for batch, mean, std in seen:
        n0, n = batch.n0, batch.n
        rollout_rows = batch.rep[n0 : n0 + n] * std
        assert all(th.isclose(actions, row, atol=1e-6).any() for row in rollout_rows)
        for block in (slice(0, n0), slice(n0 + n, None)):
            z = batch.rep[block] - mean[block] / std
            assert abs(float(z.mean())) < 0.6 and 0.6 < float(z.std()) < 1.5
