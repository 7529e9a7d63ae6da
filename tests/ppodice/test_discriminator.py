"""The hand-written discriminator pass against autograd and torch.optim.Adam."""

import copy

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer, adam_step_
from sb3_ppodice.ppodice.discriminator import DiscBatch, Discriminator, action_representation
from sb3_ppodice.ppodice.divergences import divergence_estimate

OBS = spaces.Box(-np.inf, np.inf, (5,), np.float32)


def _batch(action_space, n0=6, n=8, seed=0):
    gen = th.Generator().manual_seed(seed)
    obs = th.randn(n0 + 2 * n, 5, generator=gen, dtype=th.float64)
    if isinstance(action_space, spaces.Box):
        rep = th.randn(n0 + 2 * n, action_space.shape[0], generator=gen, dtype=th.float64)
    else:
        rep = th.softmax(th.randn(n0 + 2 * n, action_space.n, generator=gen, dtype=th.float64), dim=1)
    return DiscBatch(obs, rep, n0, n)


def _pair(action_space, activation=nn.ReLU, **kwargs):
    th.manual_seed(0)
    # float64: Adam divides by sqrt(v), which turns float32 rounding on near-zero gradients into visible noise
    disc = Discriminator(OBS, action_space, [16, 12], activation_fn=activation).double()
    disc.extract = lambda obs: obs  # SB3's preprocess_obs casts to float32; flat Box features are the obs
    disc_ref = copy.deepcopy(disc)
    fast = DiscriminatorTrainer(disc, 1e-2, "kl", 0.9, 1e-2, 0.5, use_fast_path=True, **kwargs)
    slow = DiscriminatorTrainer(disc_ref, 1e-2, "kl", 0.9, 1e-2, 0.5, use_fast_path=False, **kwargs)
    assert fast.fast and not slow.fast
    return fast, slow


@pytest.mark.parametrize("action_space", [spaces.Box(-1, 1, (3,)), spaces.Discrete(4)])
@pytest.mark.parametrize("activation", [nn.ReLU, nn.Tanh, nn.LeakyReLU, nn.ELU])
@pytest.mark.parametrize("divergence", ["kl", "chi2"])
def test_fast_steps_equal_autograd_steps(action_space, activation, divergence):
    """Same init, same batches: the hand-written steps (ortho penalty, clipping, Adam) track autograd's."""
    fast, slow = _pair(action_space, activation)
    fast.divergence = slow.divergence = divergence
    for seed in range(4):
        batch = _batch(action_space, seed=seed)
        loss_fast = fast.train_steps(batch, 3)
        loss_slow = slow.train_steps(batch, 3)
        assert loss_fast == pytest.approx(loss_slow, rel=1e-9, abs=1e-12)
    moved = 0.0
    for p_fast, p_slow, p_init in zip(
        fast.disc.parameters(), slow.disc.parameters(), _pair(action_space, activation)[1].params
    ):
        th.testing.assert_close(p_fast, p_slow, rtol=1e-9, atol=1e-10)
        moved += float((p_fast - p_init).abs().sum())
    assert moved > 1e-2  # the steps did something


def test_fast_gradient_equals_autograd_gradient_before_clipping():
    action_space = spaces.Box(-1, 1, (2,))
    fast, slow = _pair(action_space)
    fast.max_grad_norm = slow.max_grad_norm = 1e9  # no clipping
    batch = _batch(action_space)
    x = fast._fast_inputs(batch)
    with th.no_grad():
        acts = fast._fast_forward(x)
        g = fast._fast_outputs(acts, batch.rep)
        _, d_g, _ = fast._output_grads(g, batch.n0, batch.n)
        fast._fast_backward(acts, -d_g[:, None], into_grads=True)
    g_ref = slow.disc(batch.obs, batch.rep)
    loss = -divergence_estimate("kl", g_ref[:6], g_ref[6:14], g_ref[14:], 0.9)
    loss.backward()
    for lin, d_w, d_b in zip(slow.disc.linears, fast._weight_grads, fast._bias_grads):
        th.testing.assert_close(d_w, lin.weight.grad, rtol=1e-9, atol=1e-12)
        th.testing.assert_close(d_b, lin.bias.grad, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("action_space", [spaces.Box(-1, 1, (3,)), spaces.Discrete(4)])
def test_action_gradient_equals_autograd(action_space):
    fast, slow = _pair(action_space)
    batch = _batch(action_space)
    est_fast = fast.estimate(batch, need_rep_grad=True)
    est_slow = slow.estimate(batch, need_rep_grad=True)
    rep = batch.rep.clone().requires_grad_(True)
    g = slow.disc(batch.obs, rep)
    d = divergence_estimate("kl", g[:6], g[6:14], g[14:], 0.9)
    (d_rep,) = th.autograd.grad(d, rep)
    assert est_fast.d_rep is not None and est_slow.d_rep is not None
    th.testing.assert_close(est_fast.d_rep, d_rep, rtol=1e-9, atol=1e-12)
    th.testing.assert_close(est_slow.d_rep, d_rep, rtol=1e-9, atol=1e-12)
    assert float(est_fast.estimate) == pytest.approx(float(d), rel=1e-5)


def test_manual_adam_equals_torch_adam_and_keeps_its_state_layout():
    gen = th.Generator().manual_seed(1)
    p1 = nn.Parameter(th.randn(10, generator=gen))
    p2 = nn.Parameter(p1.detach().clone())
    opt1 = th.optim.Adam([p1], lr=3e-2, eps=1e-5)
    opt2 = th.optim.Adam([p2], lr=3e-2, eps=1e-5)
    for _ in range(5):
        grad = th.randn(10, generator=gen)
        adam_step_(p1, grad, opt1)
        p2.grad = grad.clone()
        opt2.step()
    th.testing.assert_close(p1, p2, rtol=1e-6, atol=1e-7)
    state1, state2 = opt1.state_dict()["state"][0], opt2.state_dict()["state"][0]
    assert set(state1) == set(state2)
    assert float(state1["step"]) == float(state2["step"]) == 5


def test_ortho_penalty_by_hand():
    disc = Discriminator(OBS, spaces.Box(-1, 1, (1,)), [3])
    with th.no_grad():
        disc.linears[0].weight.copy_(th.tensor([[1.0, 0, 0, 0, 0, 0], [1.0, 1.0, 0, 0, 0, 0], [0, 0, 2.0, 0, 0, 0]]))
        disc.linears[1].weight.copy_(th.tensor([[1.0, 2.0, 3.0]]))
    # W W^T off-diagonal: (0,1) = 1, (1,0) = 1, others 0 -> sum of squares 2; 1-row output layer adds nothing
    assert float(disc.orthogonality_penalty()) == pytest.approx(2.0)


def test_action_representation():
    md = spaces.MultiDiscrete([2, 3])
    rep = action_representation(md, th.tensor([[1.0, 2.0], [0.0, 0.0]]))
    th.testing.assert_close(rep, th.tensor([[0.0, 1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 1.0, 0.0, 0.0]]))
    rep = action_representation(spaces.Discrete(3), th.tensor([[2.0], [0.0]]))
    th.testing.assert_close(rep, th.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))


@pytest.mark.parametrize("use_fast_path", [True, False])
def test_weight_decay_equals_adamw(use_fast_path):
    """disc_weight_decay: the same trajectory as torch.optim.AdamW on the same loss (both paths)."""
    th.manual_seed(0)
    disc = Discriminator(OBS, spaces.Box(-1, 1, (3,)), [16, 12]).double()
    disc.extract = lambda obs: obs
    reference = copy.deepcopy(disc)
    trainer = DiscriminatorTrainer(disc, 1e-2, "kl", 0.9, 0.0, 1e9, use_fast_path=use_fast_path, weight_decay=0.3)
    adamw = th.optim.AdamW(reference.parameters(), lr=1e-2, eps=1e-5, weight_decay=0.3)
    for seed in range(3):
        batch = _batch(spaces.Box(-1, 1, (3,)), seed=seed)
        trainer.train_steps(batch, 2)
        for _ in range(2):
            g = reference(batch.obs, batch.rep)
            loss = -divergence_estimate("kl", g[: batch.n0], g[batch.n0 : batch.n0 + batch.n], g[batch.n0 + batch.n :], 0.9)
            adamw.zero_grad()
            loss.backward()
            adamw.step()
    for a, b in zip(disc.parameters(), reference.parameters()):
        th.testing.assert_close(a, b, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("action_space", [spaces.Box(-1, 1, (3,)), spaces.Discrete(4)])
def test_output_penalty_fast_equals_autograd_and_is_the_stated_loss(action_space):
    """
    disc_output_penalty: the hand-written step equals autograd's on ``-D + alpha * mean(g^2)`` (written there as
    ``g.pow(2).mean()``), differs from the step without it, and the logged loss stays ``-D``.
    """
    fast, slow = _pair(action_space, output_penalty=0.3)
    plain, _ = _pair(action_space)
    batch = _batch(action_space)
    loss_fast, loss_slow, loss_plain = fast.train_steps(batch, 1), slow.train_steps(batch, 1), plain.train_steps(batch, 1)
    assert loss_fast == pytest.approx(loss_slow, rel=1e-9) and loss_fast == pytest.approx(loss_plain, rel=1e-9)
    for p_fast, p_slow in zip(fast.disc.parameters(), slow.disc.parameters()):
        th.testing.assert_close(p_fast, p_slow, rtol=1e-9, atol=1e-10)
    assert any(not th.equal(a, b) for a, b in zip(fast.disc.parameters(), plain.disc.parameters()))
