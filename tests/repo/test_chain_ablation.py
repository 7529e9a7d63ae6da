"""benchmarks/chain_ablation.py: each class drops one part of the chain rule's policy term and keeps the other."""

import pytest
import torch as th

from benchmarks.chain_ablation import ChainPolicyKLOnly, ChainStateOnly
from sb3_ppodice import PPODICE

SMALL = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu", divergence_estimator="chain", dice_lambda=0.0)


def _flat(grads: tuple[th.Tensor | None, ...], params: list[th.Tensor]) -> th.Tensor:
    return th.cat([(g if g is not None else th.zeros_like(p)).reshape(-1) for g, p in zip(grads, params)])


def _term_gradients(cls: type[PPODICE]) -> tuple[th.Tensor, th.Tensor, float]:
    """
    One minibatch's policy-term gradient after the policy moved off the rollout's, and its closed-form KL's (lambda 0 in
    training, so that every class trains the same model; the term is taken by hand).
    """
    model = cls("MlpPolicy", "Pendulum-v1", **SMALL).learn(128)
    model._store_old_distribution()
    with th.no_grad():  # the same move for every class: the ratios and the KL are not trivial
        for p in model.policy.parameters():
            p.add_(0.05 * th.randn(p.shape, generator=th.Generator().manual_seed(4)))
    data = next(model.rollout_buffer.get(32))
    out = model._evaluate_with_distribution(data.observations, data.actions)
    ratio = th.exp(out.log_prob - data.old_log_prob)
    batch, kl = model._chain_minibatch(data, ratio, out.distribution)
    estimate, surrogate = model._chain_surrogate(batch, ratio, kl)
    params = [p for p in model.policy.parameters() if p.requires_grad]
    grads = th.autograd.grad(surrogate, params, retain_graph=True, allow_unused=True)
    kl_grads = th.autograd.grad(kl.mean(), params, allow_unused=True)
    return _flat(grads, params), _flat(kl_grads, params), estimate


def test_the_two_parts_add_up_to_the_chain_rule_and_the_estimate_is_kept() -> None:
    full, _, estimate = _term_gradients(PPODICE)
    kl_only, kl_grad, estimate_kl = _term_gradients(ChainPolicyKLOnly)
    state_only, _, estimate_state = _term_gradients(ChainStateOnly)
    assert estimate_kl == pytest.approx(estimate) and estimate_state == pytest.approx(estimate)
    assert th.allclose(kl_only, kl_grad, atol=1e-7)  # the KL-only term is the closed-form KL's gradient
    assert th.allclose(kl_only + state_only, full, atol=1e-6, rtol=1e-5)
    # the test can tell a dropped part: both parts move the policy
    assert float(kl_only.norm()) > 1e-4 and float(state_only.norm()) > 1e-5
    assert not th.allclose(kl_only, full) and not th.allclose(state_only, full)
