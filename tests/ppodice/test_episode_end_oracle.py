"""
With pi_theta = pi_old on an env that terminates, the divergence estimate is ~0 and the discriminator stays
bounded. Cutting the bootstrap at terminations ("gamma * (1 - done)") makes the DV objective unbounded instead
(``docs/algorithm.md``); continuing from the reset state, as PPODICE does, keeps it at zero.
"""

import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.discriminator import action_representation


class _RecordDivergence(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.values: list[float] = []

    def _on_rollout_start(self) -> None:
        if "train/divergence" in self.model.logger.name_to_value:
            self.values.append(self.model.logger.name_to_value["train/divergence"])

    def _on_step(self) -> bool:
        return True


@pytest.mark.parametrize("divergence", ["kl", "chi2"])
def test_estimate_is_zero_when_the_policy_does_not_move(divergence):
    # The policy's rate is ~0 (so pi_theta = pi_old) while the discriminator's (c * rate) is a usual 3e-3.
    model = PPODICE(
        "MlpPolicy",
        "CartPole-v1",
        learning_rate=1e-12,
        disc_lr_factor=3e9,
        n_steps=512,
        batch_size=64,
        n_epochs=4,
        divergence=divergence,
        seed=0,
    )
    before = [p.detach().clone() for p in model.policy.parameters()]
    recorder = _RecordDivergence()
    model.learn(512 * 5, callback=recorder)
    recorder.values.append(model.logger.name_to_value["train/divergence"])
    assert max(float((a - b).abs().max()) for a, b in zip(before, model.policy.parameters())) < 1e-6
    assert len(recorder.values) == 5
    assert all(abs(v) < 0.05 for v in recorder.values), recorder.values
    buf = model.rollout_buffer
    with th.no_grad():
        g = model.discriminator(
            th.as_tensor(buf.observations), action_representation(model.action_space, th.as_tensor(buf.actions))
        )
    assert float(g.abs().max()) < 5.0
    assert buf.episode_starts.sum() > 5  # the rollouts did contain terminations
