"""disc_lr_factor="auto": the paper's c = 10 on its MuJoCo recipe, the same per-sample budget elsewhere (issue 10)."""

import pytest

from sb3_ppodice import PPODICE
from sb3_ppodice.common import config
from sb3_ppodice.ppodice.ppodice import AUTO_DISC_LR_BUDGET, auto_disc_lr_factor


def test_auto_is_the_papers_c_on_the_papers_recipe() -> None:
    assert auto_disc_lr_factor(3e-4, 10, 5) == pytest.approx(10.0, rel=1e-15)  # the paper's c on its recipe
    assert auto_disc_lr_factor(1e-3, 20, 5) == pytest.approx(1.5, rel=1e-12)  # the zoo's CartPole
    assert auto_disc_lr_factor(1e-3, 20, 5) * 1e-3 * 20 * 5 == pytest.approx(AUTO_DISC_LR_BUDGET)
    with pytest.raises(ValueError, match="positive initial learning rate"):
        auto_disc_lr_factor(0.0, 10, 5)


@pytest.mark.parametrize("env_id, expected_c", [("CartPole-v1", 1.5), ("Hopper-v5", 10.0)])
def test_shipped_entries_resolve_auto(env_id: str, expected_c: float) -> None:
    hyperparams = config.resolve_hyperparams("ppodice", config.load_hyperparams("ppodice", env_id))
    assert hyperparams["disc_lr_factor"] == "auto"
    kwargs = {k: hyperparams[k] for k in ("learning_rate", "n_epochs", "disc_lr_factor", "n_disc_steps")}
    model = PPODICE("MlpPolicy", env_id, n_steps=64, batch_size=64, **kwargs)
    assert model.disc_lr_factor_value == pytest.approx(expected_c, rel=1e-9)
    assert model.disc_optimizer.param_groups[0]["lr"] == pytest.approx(expected_c * model.lr_schedule(1.0))


def test_a_float_is_used_as_given_and_logged_rate_follows() -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, n_epochs=1, disc_lr_factor=2.5)
    model.learn(32)
    assert model.disc_lr_factor_value == 2.5
    assert model.logger.name_to_value["train/disc_learning_rate"] == pytest.approx(2.5 * 3e-4)
