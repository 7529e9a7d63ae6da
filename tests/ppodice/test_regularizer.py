"""The policy regulariser: its surrogate's gradient equals the gradient of the divergence estimate itself."""

import pytest
import torch as th

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.discriminator import DiscBatch, action_representation
from sb3_ppodice.ppodice.divergences import divergence_estimate
from sb3_ppodice.ppodice.regularizer import pathwise_surrogate, sample_representation


@pytest.mark.parametrize("env_id, use_sde", [("Pendulum-v1", False), ("Pendulum-v1", True), ("CartPole-v1", False)])
@pytest.mark.parametrize("divergence", ["kl", "chi2"])
def test_surrogate_gradient_is_the_divergence_gradient(env_id, divergence, use_sde):
    model = PPODICE("MlpPolicy", env_id, n_steps=64, batch_size=64, n_epochs=1, divergence=divergence, use_sde=use_sde, seed=0)
    model.learn(64)
    data = next(model.rollout_buffer.get(64))
    n = data.observations.shape[0]
    params = list(model.policy.parameters())
    gen = th.Generator().manual_seed(5)
    sample_0 = sample_representation(model.policy.get_distribution(data.observations), gen)
    sample_n = sample_representation(model.policy.get_distribution(data.next_observations), gen)
    rep = action_representation(model.action_space, data.actions)
    obs = th.cat([data.observations, data.observations, data.next_observations])

    batch = DiscBatch(obs, th.cat([sample_0.rep.detach(), rep, sample_n.rep.detach()]), n, n)
    est = model.disc_trainer.estimate(batch, need_rep_grad=True)
    assert est.d_rep is not None
    surrogate = pathwise_surrogate(sample_0, est.d_rep[:n]) + pathwise_surrogate(sample_n, est.d_rep[2 * n :])
    ours = th.autograd.grad(surrogate, params, allow_unused=True, retain_graph=True)

    g = model.discriminator(obs, th.cat([sample_0.rep, rep, sample_n.rep]))
    reference = divergence_estimate(divergence, g[:n], g[n : 2 * n], g[2 * n :], model.gamma)
    expected = th.autograd.grad(reference, params, allow_unused=True)
    assert float(est.estimate) == pytest.approx(float(reference), rel=1e-5, abs=1e-7)
    nonzero = 0
    for a, b in zip(ours, expected):
        if b is None:
            assert a is None or float(a.abs().max()) == 0.0
            continue
        th.testing.assert_close(a, b, rtol=1e-4, atol=1e-7)
        nonzero += int(float(b.abs().max()) > 0)
    assert nonzero > 0  # the regulariser reaches the actor
