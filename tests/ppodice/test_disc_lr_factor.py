"""
disc_lr_factor: "auto" holds the discriminator's Adam movement per update at DISC_STEP_BUDGET across recipes, scaled
down where its widest linear layer reads more than 64 inputs; "per_sample" is version 0.1's rule (the paper's c = 10
on its MuJoCo recipe).
"""

import pytest
from gymnasium import spaces

from sb3_ppodice import PPODICE
from sb3_ppodice.experiments import config
from sb3_ppodice.ppodice.settings import (
    DISC_FAN_IN_REFERENCE,
    DISC_STEP_BUDGET,
    PER_SAMPLE_DISC_LR_BUDGET,
    auto_disc_lr_factor,
    fan_in_scale,
    per_sample_disc_lr_factor,
)

from image_helpers import ImageEnv
from model_zip_helpers import saved_before


def test_auto_counts_every_adam_step() -> None:
    # the paper's MuJoCo recipe: 10 epochs x 32 minibatches x K at lr 3e-4
    assert auto_disc_lr_factor(3e-4, 10, 5, 32) == pytest.approx(0.15 / (3e-4 * 10 * 32 * 5), rel=1e-15)
    assert auto_disc_lr_factor(3e-4, 10, 1, 32) == pytest.approx(1.5625, rel=1e-12)
    # the zoo's CartPole: 20 epochs x 1 minibatch x K 5 at lr 1e-3 keeps version 0.1's c = 1.5
    assert auto_disc_lr_factor(1e-3, 20, 5, 1) == pytest.approx(1.5, rel=1e-12)
    assert auto_disc_lr_factor(1e-3, 20, 5, 4) * 1e-3 * 20 * 4 * 5 == pytest.approx(DISC_STEP_BUDGET)
    with pytest.raises(ValueError, match="positive finite initial learning rate"):
        auto_disc_lr_factor(0.0, 10, 5, 1)


def test_per_sample_is_the_papers_c_on_the_papers_recipe() -> None:
    assert per_sample_disc_lr_factor(3e-4, 10, 5) == pytest.approx(10.0, rel=1e-15)
    assert per_sample_disc_lr_factor(1e-3, 20, 5) * 1e-3 * 20 * 5 == pytest.approx(PER_SAMPLE_DISC_LR_BUDGET)
    with pytest.raises(ValueError, match="positive finite initial learning rate"):
        per_sample_disc_lr_factor(float("inf"), 10, 5)


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Hopper-v5"])
def test_shipped_entries_resolve_auto(env_id: str) -> None:
    hyperparams = config.resolve_hyperparams("ppodice", config.load_hyperparams("ppodice", env_id))
    assert hyperparams["disc_lr_factor"] == "auto"
    keys = ("learning_rate", "n_steps", "batch_size", "n_epochs", "disc_lr_factor", "n_disc_steps")
    model = PPODICE("MlpPolicy", env_id, **{k: hyperparams[k] for k in keys if k in hyperparams})
    steps = model.n_epochs * model.n_minibatches * model.n_disc_steps
    assert model.disc_steps_per_update == steps
    # the budget: c * lr(1) * (Adam steps per update)
    assert model.disc_lr_factor_value * model.lr_schedule(1.0) * steps == pytest.approx(DISC_STEP_BUDGET, rel=1e-9)
    assert model.disc_optimizer.param_groups[0]["lr"] == pytest.approx(model.disc_lr_factor_value * model.lr_schedule(1.0))


def test_minibatches_round_up() -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=100, batch_size=32, n_epochs=3, n_disc_steps=2)
    assert model.n_minibatches == 4 and model.disc_steps_per_update == 24


def test_a_float_is_used_as_given_and_logged_rate_follows() -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, n_epochs=1, disc_lr_factor=2.5)
    model.learn(32)
    assert model.disc_lr_factor_value == 2.5
    assert model.logger.name_to_value["train/disc_learning_rate"] == pytest.approx(2.5 * 3e-4)


def test_fan_in_scale_is_one_up_to_the_reference_and_its_ratio_beyond() -> None:
    assert DISC_FAN_IN_REFERENCE == 64
    assert fan_in_scale(4) == fan_in_scale(64) == 1.0
    assert fan_in_scale(512) == 0.125 and fan_in_scale(256) == 0.25
    assert fan_in_scale(365) == pytest.approx(64 / 365, rel=1e-15)  # Humanoid-v5: 348 observations + 17 actions
    assert fan_in_scale(10_000, reference=None) == 1.0
    # Breakout with the paper's Atari recipe (4 epochs x 4 minibatches x K 1 at lr 2.5e-4) on the Nature CNN's 512
    assert auto_disc_lr_factor(2.5e-4, 4, 1, 4) == pytest.approx(37.5, rel=1e-12)
    assert auto_disc_lr_factor(2.5e-4, 4, 1, 4, fan_in=512) == pytest.approx(4.6875, rel=1e-12)
    assert auto_disc_lr_factor(2.5e-4, 4, 1, 4, fan_in=64) == auto_disc_lr_factor(2.5e-4, 4, 1, 4)
    with pytest.raises(ValueError, match="fan_in=0"):
        fan_in_scale(0)


@pytest.mark.parametrize(
    "env_id, net_arch, estimator, fan_in",
    [
        ("CartPole-v1", None, "joint", 64),  # Discrete: the Q-style head reads the 4 observations; hidden layers read 64
        ("Hopper-v5", None, "joint", 64),  # 11 observations + 3 actions
        ("Pendulum-v1", [256, 256], "joint", 256),  # a wider hidden layer than the reference
        ("Pendulum-v1", [], "joint", 4),  # linear: 3 observations + 1 action
        ("Pendulum-v1", [], "auto", 3),  # the chain rule's state discriminator: 3 observations, no action
    ],
)
def test_the_fan_in_of_mlp_discriminators(env_id: str, net_arch: list[int] | None, estimator: str, fan_in: int) -> None:
    model = PPODICE(
        "MlpPolicy",
        env_id,
        n_steps=64,
        batch_size=64,
        n_epochs=1,
        disc_net_arch=net_arch,
        divergence_estimator=estimator,
        device="cpu",
    )
    assert model.disc_fan_in == fan_in
    budget = model.disc_lr_factor_value * model.lr_schedule(1.0) * model.disc_steps_per_update
    assert budget == pytest.approx(DISC_STEP_BUDGET * min(1.0, 64 / fan_in), rel=1e-9)


def test_the_policys_cnn_features_scale_c_down_and_old_zips_keep_theirs(tmp_path) -> None:
    # the Nature CNN's 512 features: c is auto's times 64 / 512 (37.5 -> 4.69 on Breakout's recipe)
    kwargs = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "seed": 0, "device": "cpu"}
    model = PPODICE("CnnPolicy", ImageEnv(spaces.Discrete(4)), **kwargs)
    assert model.disc_input == "policy_features" and model.disc_fan_in == 512
    unscaled = auto_disc_lr_factor(model.lr_schedule(1.0), 1, 1, 1)
    assert model.disc_lr_factor_value == pytest.approx(unscaled / 8, rel=1e-12)
    model.learn(32)
    assert model.logger.name_to_value["train/disc_learning_rate"] == pytest.approx(model.disc_lr_factor_value * 3e-4)
    model.save(tmp_path / "new.zip")
    assert PPODICE.load(tmp_path / "new.zip", device="cpu").disc_lr_factor_value == model.disc_lr_factor_value
    # a zip saved before the rule trains on with the c it was saved with
    saved_before(tmp_path / "new.zip", tmp_path / "old.zip", ("disc_fan_in_reference",))
    old = PPODICE.load(tmp_path / "old.zip", env=ImageEnv(spaces.Discrete(4)), device="cpu")
    assert old.disc_fan_in_reference is None and old.disc_lr_factor_value == pytest.approx(unscaled, rel=1e-12)
    old.learn(32)
    assert old.logger.name_to_value["train/disc_learning_rate"] == pytest.approx(unscaled * 3e-4)


def test_the_rule_can_be_turned_off_or_moved() -> None:
    kwargs = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "seed": 0, "device": "cpu"}
    unscaled = PPODICE("CnnPolicy", ImageEnv(spaces.Discrete(4)), disc_fan_in_reference=None, **kwargs)
    wider = PPODICE("CnnPolicy", ImageEnv(spaces.Discrete(4)), disc_fan_in_reference=256, **kwargs)
    assert unscaled.disc_fan_in == wider.disc_fan_in == 512
    assert wider.disc_lr_factor_value == pytest.approx(unscaled.disc_lr_factor_value / 2, rel=1e-12)
    with pytest.raises(ValueError, match=r"disc_fan_in_reference=0"):
        PPODICE("MlpPolicy", "CartPole-v1", disc_fan_in_reference=0)
