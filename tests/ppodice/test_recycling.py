"""Recycling of dormant discriminator units (ReDo): what changes, what does not, on both paths."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer
from sb3_ppodice.ppodice.discriminator import DiscBatch, Discriminator

OBS = spaces.Box(-np.inf, np.inf, (3,), np.float32)


BOX = spaces.Box(-1, 1, (2,))


def _trainer(fast: bool, action_space: spaces.Space = BOX) -> DiscriminatorTrainer:
    th.manual_seed(0)
    disc = Discriminator(OBS, action_space, [8, 8])
    return DiscriminatorTrainer(disc, 1e-2, "kl", 0.9, 0.0, 0.5, use_fast_path=fast)


def _batch(rep_dim: int = 2, n: int = 40) -> DiscBatch:
    gen = th.Generator().manual_seed(1)
    return DiscBatch(th.randn(3 * n, 3, generator=gen), th.randn(3 * n, rep_dim, generator=gen), n, n)


def _moments(trainer: DiscriminatorTrainer, param: th.Tensor) -> list[th.Tensor]:
    return [m.clone() for m in trainer._adam_moments(param)]


@pytest.mark.parametrize("fast", [True, False])
def test_a_dead_unit_is_recycled_and_the_output_does_not_change(fast: bool) -> None:
    trainer = _trainer(fast)
    assert trainer.fast is fast
    batch = _batch()
    trainer.train_steps(batch, 3)  # Adam moments exist
    first, second, _ = trainer.disc.linears
    with th.no_grad():
        first.bias[[2, 5]] = -1e3  # units 2 and 5 of layer 1 never fire
    health = trainer.health(batch)
    assert health.unit_scores[0][[2, 5]].max() == 0.0
    assert (health.unit_scores[0].mean() - 1.0).abs() < 1e-6  # scores are relative to the layer's mean
    before_out = trainer.outputs(batch.obs, batch.rep)
    weights_before = [p.detach().clone() for p in trainer.disc.parameters()]
    moments_before = {name: _moments(trainer, p) for name, p in trainer.disc.named_parameters()}

    n = trainer.recycle_(health.unit_scores, 0.025, th.Generator().manual_seed(3))

    assert n >= 2
    recycled = th.nonzero(health.unit_scores[0] <= 0.025).flatten().tolist()
    assert {2, 5} <= set(recycled)
    # the output is unchanged: the new units' outgoing weights are zero, the old ones gave 0
    th.testing.assert_close(trainer.outputs(batch.obs, batch.rep), before_out, rtol=0, atol=1e-5)
    assert th.all(first.bias[recycled] == 0)
    assert th.all(second.weight[:, recycled] == 0)
    assert not th.allclose(first.weight[recycled], weights_before[0][recycled])
    kept = [i for i in range(8) if i not in recycled]
    assert th.equal(first.weight[kept], weights_before[0][kept])
    for after, before in zip(_moments(trainer, first.weight), moments_before["net.0.weight"]):
        assert th.all(after[recycled] == 0) and th.equal(after[kept], before[kept])
    for after, before in zip(_moments(trainer, second.weight), moments_before["net.2.weight"]):
        assert th.all(after[:, recycled] == 0) and th.equal(after[:, kept], before[:, kept])
    # the recycled units fire again
    assert trainer.health(batch).unit_scores[0][[2, 5]].min() > 0


def test_both_paths_recycle_alike() -> None:
    batch = _batch()
    results = []
    for fast in (True, False):
        trainer = _trainer(fast)
        trainer.train_steps(batch, 2)
        with th.no_grad():
            trainer.disc.linears[1].bias[[0, 7]] = -1e3
        trainer.recycle_(trainer.health(batch).unit_scores, 0.0, th.Generator().manual_seed(3))
        trainer.train_steps(batch, 2)
        results.append([p.detach().clone() for p in trainer.disc.parameters()])
    for fast_p, slow_p in zip(*results):
        th.testing.assert_close(fast_p, slow_p, rtol=1e-4, atol=1e-5)


def test_nothing_dormant_nothing_changes() -> None:
    trainer = _trainer(True)
    batch = _batch()
    before = [p.detach().clone() for p in trainer.disc.parameters()]
    scores = trainer.health(batch).unit_scores
    assert trainer.recycle_(scores, 0.0, th.Generator().manual_seed(0)) == 0
    assert all(th.equal(a, b) for a, b in zip(before, trainer.disc.parameters()))


def test_q_head_outgoing_columns_are_zeroed() -> None:
    trainer = _trainer(True, spaces.Discrete(3))
    batch = _batch(rep_dim=3)
    with th.no_grad():
        trainer.disc.linears[1].bias[4] = -1e3
    before = trainer.outputs(batch.obs, batch.rep)
    assert trainer.recycle_(trainer.health(batch).unit_scores, 0.0, th.Generator().manual_seed(0)) >= 1
    assert th.all(trainer.disc.linears[2].weight[:, 4] == 0)
    th.testing.assert_close(trainer.outputs(batch.obs, batch.rep), before, rtol=0, atol=1e-5)


def test_ppodice_logs_recycled_units_and_none_turns_it_off() -> None:
    small = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0)
    model = PPODICE("MlpPolicy", "CartPole-v1", disc_recycle_threshold=0.5, **small).learn(128)
    assert "train/disc_recycled" in model.logger.name_to_value
    off = PPODICE("MlpPolicy", "CartPole-v1", disc_recycle_threshold=None, **small).learn(128)
    assert "train/disc_recycled" not in off.logger.name_to_value
