"""
disc_lr_factor: "auto" holds the discriminator's Adam movement per update at DISC_STEP_BUDGET across recipes;
"per_sample" is version 0.1's rule (the paper's c = 10 on its MuJoCo recipe).
"""

import pytest

from sb3_ppodice import PPODICE
from sb3_ppodice.experiments import config
from sb3_ppodice.ppodice.settings import (
    DISC_STEP_BUDGET,
    PER_SAMPLE_DISC_LR_BUDGET,
    auto_disc_lr_factor,
    per_sample_disc_lr_factor,
)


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
