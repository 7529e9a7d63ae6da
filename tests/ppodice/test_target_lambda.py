"""dice_lambda="target": PPO's adaptive-KL rule for lambda, against the logged divergence."""

import itertools

import pytest

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.divergences import target_lambda_update
from sb3_ppodice.ppodice.settings import TARGET_LAMBDA_BOUNDS, TARGET_LAMBDA_INIT


@pytest.mark.parametrize(
    "divergence, expected",
    [(0.151, 2.0), (0.15, 1.0), (0.1, 1.0), (0.0667, 1.0), (0.0666, 0.5), (-1.0, 0.5), (float("nan"), 1.0)],
)
def test_rule(divergence: float, expected: float) -> None:
    assert target_lambda_update(1.0, divergence, 0.1) == expected


def test_bounds() -> None:
    assert target_lambda_update(0.01, 0.0, 0.1, (0.01, 100.0)) == 0.01
    assert target_lambda_update(80.0, 1.0, 0.1, (0.01, 100.0)) == 100.0


def test_ppodice_applies_the_rule_between_updates(tmp_path) -> None:
    from stable_baselines3.common.callbacks import BaseCallback

    rows: list[tuple[float, float, float]] = []

    class Record(BaseCallback):
        def _on_rollout_start(self) -> None:
            values = self.model.logger.name_to_value
            if "train/divergence" in values:
                rows.append((values["train/dice_lambda"], values["train/divergence"], self.model.target_lambda))

        def _on_step(self) -> bool:
            return True

    model = PPODICE(
        "MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32, n_epochs=2, seed=0, dice_lambda="target", target_divergence=0.05
    )
    assert model.target_lambda == TARGET_LAMBDA_INIT
    model.learn(64 * 5, callback=Record())
    assert len(rows) == 4
    assert rows[0][0] == pytest.approx(TARGET_LAMBDA_INIT)
    for used, divergence, following in rows:
        assert following == target_lambda_update(used, divergence, 0.05, TARGET_LAMBDA_BOUNDS)
    for (_, _, following), (used, _, _) in itertools.pairwise(rows):
        assert used == pytest.approx(following)
    # lambda is part of the saved state
    model.save(tmp_path / "m.zip")
    assert PPODICE.load(tmp_path / "m.zip").target_lambda == model.target_lambda
