"""Save / load restores the discriminator, its optimizer and every PPODICE hyperparameter exactly."""

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from sb3_ppodice import PPODICE

from model_zip_helpers import saved_before

KWARGS = dict(
    n_steps=64,
    batch_size=32,
    n_epochs=2,
    seed=1,
    divergence="chi2",
    dice_lambda=0.3,
    lambda_quantile=0.8,
    n_disc_steps=2,
    disc_lr_factor=3.0,
    disc_lr_schedule="constant",
    disc_net_arch=[32, 16],
    disc_activation_fn=th.nn.Tanh,
    disc_ortho_coef=2e-4,
    disc_max_grad_norm=0.7,
    initial_states="episode_starts",
    initial_states_capacity=123,
)


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_round_trip(tmp_path, env_id):
    model = PPODICE("MlpPolicy", env_id, **KWARGS).learn(128)
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = PPODICE.load(path, env=model.get_env())

    for name, value in KWARGS.items():
        if name != "seed":
            assert getattr(loaded, name) == value, name
    for (k1, v1), (k2, v2) in zip(model.discriminator.state_dict().items(), loaded.discriminator.state_dict().items()):
        assert k1 == k2 and th.equal(v1, v2), k1
    s1, s2 = model.disc_optimizer.state_dict(), loaded.disc_optimizer.state_dict()
    assert s1["param_groups"][0]["lr"] == s2["param_groups"][0]["lr"]
    assert s1["state"].keys() == s2["state"].keys() and len(s1["state"]) > 0
    for key in s1["state"]:
        for name in ("step", "exp_avg", "exp_avg_sq"):
            assert th.equal(s1["state"][key][name], s2["state"][key][name]), name
    # the loaded optimizer really drives the loaded weights (the fast path's flat tensor is re-bound)
    assert loaded.disc_trainer.fast
    assert loaded.discriminator.linears[0].weight.data_ptr() == loaded.disc_trainer.flat.data_ptr()

    obs = model.get_env().reset()
    for _ in range(5):
        a1, _ = model.predict(obs, deterministic=True)
        a2, _ = loaded.predict(obs, deterministic=True)
        np.testing.assert_array_equal(a1, a2)

    before = [p.detach().clone() for p in loaded.discriminator.parameters()]
    loaded.learn(128, reset_num_timesteps=False)
    assert loaded.num_timesteps == 256
    assert any(not th.equal(a, b) for a, b in zip(before, loaded.discriminator.parameters()))


def test_ppo_zip_is_refused_with_a_pointer_to_from_ppo(tmp_path):
    ppo = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, seed=0).learn(64)
    path = tmp_path / "ppo.zip"
    ppo.save(path)
    with pytest.raises(ValueError, match="from_ppo"):
        PPODICE.load(path)
    model = PPODICE.from_ppo(str(path), env=ppo.get_env(), n_disc_steps=1)
    for a, b in zip(ppo.policy.parameters(), model.policy.parameters()):
        assert th.equal(a, b)
    assert model.n_disc_steps == 1 and model.n_steps == 64
    model.learn(64)


def test_a_version_0_1_zip_trains_on_as_it_did(tmp_path):
    """0.1 zips have no recycling keys and their "auto" was today's "per_sample": loading keeps that behaviour."""
    model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32, n_epochs=1, seed=0)
    model.save(tmp_path / "new.zip")
    without = ("disc_recycle_threshold", "target_divergence", "target_lambda")
    saved_before(tmp_path / "new.zip", tmp_path / "old.zip", without, changed={"dice_lambda": "adaptive"})
    old = PPODICE.load(tmp_path / "old.zip")
    assert old.disc_recycle_threshold is None and old.disc_lr_factor == "per_sample" and old.dice_lambda == "adaptive"
    new = PPODICE.load(tmp_path / "new.zip")
    assert new.disc_recycle_threshold == 0.025 and new.disc_lr_factor == "auto" and new.dice_lambda == "target"
