"""Discriminator health: the held-out estimate, the active units, and one warning when it is dead."""

import csv
import warnings

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import configure
from torch import nn

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer
from sb3_ppodice.ppodice.discriminator import DiscBatch, Discriminator
from sb3_ppodice.ppodice.divergences import divergence_with_grads, effective_share

OBS = spaces.Box(-np.inf, np.inf, (3,), np.float32)
SMALL = dict(n_steps=64, batch_size=64, n_epochs=1, seed=0)


def _trainer(activation: type[nn.Module] = nn.ReLU) -> DiscriminatorTrainer:
    th.manual_seed(0)
    disc = Discriminator(OBS, spaces.Box(-1, 1, (2,)), [4, 4], activation_fn=activation)
    return DiscriminatorTrainer(disc, 1e-3, "kl", 0.9, 0.0, 0.5)


def _batch(n: int = 5) -> DiscBatch:
    gen = th.Generator().manual_seed(0)
    return DiscBatch(th.randn(3 * n, 3, generator=gen), th.randn(3 * n, 2, generator=gen), n, n)


def test_active_fraction_by_hand() -> None:
    trainer = _trainer()
    first, second, _ = trainer.disc.linears
    with th.no_grad():
        first.weight.zero_()
        first.bias.copy_(th.tensor([1.0, -1.0, 1.0, -1.0]))  # units 0 and 2 always on, 1 and 3 always off
        second.weight.zero_()
        second.bias.copy_(th.tensor([1.0, 1.0, 1.0, -1.0]))  # 3 of 4 on
    health = trainer.health(_batch())
    assert health.active_fraction == pytest.approx(5 / 8)
    assert health.dead_layers == 0
    assert health.constant and health.dead  # no input reaches the output: g is the same everywhere
    # g = c everywhere: (1 - gamma) c - log mean exp(c - gamma c) = 0
    assert abs(health.estimate) < 1e-6


def test_rows_that_all_read_the_same_input_do_not_make_it_constant() -> None:
    """A rollout that stays in one state gives a state-only discriminator one input: the same g is no symptom."""
    trainer = _trainer()
    same = DiscBatch(th.ones(15, 3), th.ones(15, 2), 5, 5)
    health = trainer.health(same)
    assert not health.constant and not health.dead
    with th.no_grad():  # the same weights as test_active_fraction_by_hand's: constant on inputs that differ
        first, second, _ = trainer.disc.linears
        first.weight.zero_()
        second.weight.zero_()
    assert trainer.health(_batch()).constant and not trainer.health(same).constant
    # a state-only discriminator on one state, and a Q-style head (Discrete actions) on one state with other actions
    th.manual_seed(0)
    state_only = Discriminator(OBS, spaces.Box(-1, 1, (2,)), [4, 4], state_only=True)
    one_state = DiscBatch(th.ones(15, 3), th.zeros(15, 0), 5, 5)
    assert not DiscriminatorTrainer(state_only, 1e-3, "kl", 0.9, 0.0, 0.5).health(one_state).dead
    q_head = Discriminator(OBS, spaces.Discrete(3), [4, 4])
    actions = th.nn.functional.one_hot(th.arange(15) % 3, 3).float()
    q_trainer = DiscriminatorTrainer(q_head, 1e-3, "kl", 0.9, 0.0, 0.5)
    assert not q_trainer.health(DiscBatch(th.ones(15, 3), actions, 5, 5)).constant  # the actions differ: it tells them apart
    with th.no_grad():
        for layer in q_head.linears[:-1]:
            layer.weight.zero_()
        q_head.linears[-1].weight.zero_()  # the same value for every action: constant although the actions differ
        q_head.linears[-1].bias.fill_(0.5)
    assert q_trainer.health(DiscBatch(th.ones(15, 3), actions, 5, 5)).constant


def test_one_dead_layer_is_reported() -> None:
    trainer = _trainer()
    with th.no_grad():
        trainer.disc.linears[1].bias.fill_(-1e3)  # the second hidden layer never fires
    health = trainer.health(_batch())
    assert health.dead_layers == 1 and health.dead
    assert health.active_fraction <= 0.5


def test_a_fresh_discriminator_is_alive_and_health_takes_no_step() -> None:
    for activation in (nn.ReLU, nn.Tanh, nn.ELU):
        trainer = _trainer(activation)
        before = [p.detach().clone() for p in trainer.disc.parameters()]
        health = trainer.health(_batch(50))
        assert not health.dead and health.active_fraction > 0.5
        assert all(th.equal(a, b) for a, b in zip(before, trainer.disc.parameters()))
        # the same estimate as the trainer's own
        assert health.estimate == pytest.approx(float(trainer.estimate(_batch(50), need_rep_grad=False).estimate), rel=1e-5)


def test_dead_discriminator_warns_once(tmp_path) -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", disc_recycle_threshold=None, **SMALL)
    with th.no_grad():
        model.discriminator.linears[0].bias.fill_(-1e3)  # the fast path reads these very tensors
    with pytest.warns(RuntimeWarning, match="discriminator is dead") as record:
        model.learn(3 * 64)
    assert sum("discriminator is dead" in str(w.message) for w in record) == 1
    assert model.logger.name_to_value["train/disc_active_fraction"] <= 0.5


def test_recycling_revives_a_dead_layer(tmp_path) -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", disc_recycle_threshold=0.025, **SMALL)
    with th.no_grad():
        model.discriminator.linears[0].bias.fill_(-1e3)
    with pytest.warns(RuntimeWarning, match="discriminator is dead"):  # seen once, before the first recycling
        model.learn(3 * 64)
    # the whole first layer was recycled before the first update; the health pass of the last one sees it alive
    assert model.logger.name_to_value["train/disc_active_fraction"] > 0.5
    assert not bool((model.discriminator.linears[0].bias <= -1e2).any())


def test_healthy_discriminator_does_not_warn(tmp_path) -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", **SMALL)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        # not the calibration warning: this tiny setting's second held-out estimate is -2.9 and rests on 9 % of the
        # 64 rows, which that warning rightly reports (test_an_estimate_ruled_by_one_transition_warns_once)
        warnings.filterwarnings("ignore", message=".*rests on", category=RuntimeWarning)
        model.learn(3 * 64)
    with open(tmp_path / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    heldout = [float(r["train/divergence_heldout"]) for r in rows if r.get("train/divergence_heldout")]
    active = [float(r["train/disc_active_fraction"]) for r in rows if r.get("train/disc_active_fraction")]
    assert len(heldout) == len(active) == 2  # SB3 dumps train/* one rollout late: 3 updates, 2 rows
    assert all(np.isfinite(heldout)) and all(0 < a <= 1 for a in active)


@pytest.mark.parametrize("estimator", ["joint", "chain"])
def test_heldout_is_measured_before_the_update(estimator: str) -> None:
    """At theta = theta_old with a fresh discriminator (no step yet) it equals health() on the same rollout."""
    # no recycling, which would change the discriminator between the check and the first step
    model = PPODICE("MlpPolicy", "CartPole-v1", divergence_estimator=estimator, disc_recycle_threshold=None, **SMALL)
    seen: list[float] = []
    original = model.disc_trainer.train_steps

    def spy(batch, n_steps):
        if not seen:
            seen.append(model.logger.name_to_value["train/divergence_heldout"])
            again = model._chain_rollout_batch() if estimator == "chain" else model._rollout_batch()
            seen.append(float(model.disc_trainer.health(again).estimate))
        return original(batch, n_steps)

    model.disc_trainer.train_steps = spy  # type: ignore[method-assign]
    model.learn(64)
    if estimator == "joint":  # the same discriminator (no step yet) on the same rollout, up to the resampled a0 and a'
        assert seen[0] == pytest.approx(seen[1], abs=0.05)
    else:  # the chain rule's state batch draws nothing: the same number
        assert seen[0] == pytest.approx(seen[1], rel=1e-6, abs=1e-9)


def _ess(kind: str, g: th.Tensor, g_next: th.Tensor, gamma: float) -> float:
    return effective_share(divergence_with_grads(kind, th.zeros(1), g, g_next, gamma).d_g)


def test_effective_share_by_hand() -> None:
    """Kish's effective sample size of the weights in dD/dg, as a share of the rows, recomputed by hand."""
    g = th.tensor([0.0, 1.0, 2.0, 0.5])
    g_next = th.tensor([0.5, 0.0, 1.0, 1.0])
    gamma = 0.9
    r = [0.0 - 0.45, 1.0, 2.0 - 0.9, 0.5 - 0.9]
    w = [float(np.exp(x)) for x in r]
    assert _ess("kl", g, g_next, gamma) == pytest.approx(sum(w) ** 2 / sum(x * x for x in w) / 4, rel=1e-6)
    c = [abs(1 + x / 2) for x in r]
    assert _ess("chi2", g, g_next, gamma) == pytest.approx(sum(c) ** 2 / sum(x * x for x in c) / 4, rel=1e-6)
    # every residual the same: every row counts, whatever the value; one residual far above the rest: it rules
    assert _ess("kl", th.full((8,), 3.0), th.full((8,), -1.0), gamma) == pytest.approx(1.0)
    spike = th.zeros(8)
    spike[5] = 40.0
    assert _ess("kl", spike, th.zeros(8), gamma) == pytest.approx(1 / 8, rel=1e-6)
    assert np.isnan(effective_share(th.zeros(4)))  # chi2 with every residual at -2: no row moves the estimate


def test_health_reports_the_ess_of_the_batch_it_reads() -> None:
    trainer = _trainer()
    batch = _batch(50)
    g = trainer.outputs(batch.obs, batch.rep)
    expected = _ess("kl", g[50:100], g[100:], 0.9)
    assert trainer.health(batch).ess == pytest.approx(expected, rel=1e-6)
    assert 1 / 50 <= expected <= 1.0


def test_an_estimate_ruled_by_one_transition_warns_once() -> None:
    """
    The failure seen at 1M steps on Hopper-v5 (docs/defaults.md, "Calibration: the estimate on rare states"): the
    output on one state has drifted far below the rest, and the rows whose s' is that state rule the log-mean-exp.
    Built here by hand: a discriminator whose output is -40 on one observation, met as s' in the rollout.
    """
    model = PPODICE("MlpPolicy", "CartPole-v1", disc_recycle_threshold=None, **SMALL)
    original = model.disc_trainer.health

    def drifted(batch: DiscBatch):
        health = original(batch)
        g = model.disc_trainer.outputs(batch.obs, batch.rep)
        g_s, g_next = g[batch.n0 : batch.n0 + batch.n], g[batch.n0 + batch.n :].clone()
        g_next[3] = -40.0
        return health._replace(ess=_ess("kl", g_s, g_next, model.gamma))

    model.disc_trainer.health = drifted  # type: ignore[method-assign]
    with pytest.warns(RuntimeWarning, match="rests on") as record:
        model.learn(3 * 64)
    assert sum("rests on" in str(w.message) for w in record) == 1
    assert model.logger.name_to_value["train/divergence_ess"] < 1.5 / 64
