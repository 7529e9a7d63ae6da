"""benchmarks/estimate_convergence.py's pieces: the held-out split takes contiguous halves with each transition's three
rows, and the closed-form reference is the DV estimate of the policies' own log-ratio (0 when the policy has not moved)."""

import copy

import torch as th

from experiments_helpers import load_script

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.discriminator import DiscBatch


def test_the_split_takes_the_same_transitions_from_every_block() -> None:
    module = load_script("estimate_convergence")
    n = 5
    obs = th.arange(3 * n, dtype=th.float32)[:, None]  # row i of block b holds b * n + i
    batch = DiscBatch(obs, obs.clone(), n, n)
    second = module.rows_of(batch, 1)
    assert (second.n0, second.n) == (3, 3)
    assert second.obs.flatten().tolist() == [2, 3, 4, 7, 8, 9, 12, 13, 14]
    assert th.equal(second.rep, second.obs)
    assert module.rows_of(batch, 0).obs.flatten().tolist() == [0, 1, 5, 6, 10, 11]


def test_the_closed_form_reference_is_zero_for_an_unchanged_policy_and_the_kl_for_a_shift() -> None:
    module = load_script("estimate_convergence")
    model = PPODICE("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, seed=0, device="cpu")
    n = 4000
    obs = th.zeros(2 * n, 3)
    with th.no_grad():
        mean = model.policy.get_distribution(obs[:1]).distribution.loc.item()
    std = float(th.exp(model.policy.log_std).item())
    generator = th.Generator().manual_seed(0)
    old = copy.deepcopy(model.policy)
    # s0 block: a0 ~ pi_new; s block: a ~ pi_old (the same here)
    draws = mean + std * th.randn(2 * n, 1, generator=generator)
    batch = DiscBatch(th.cat([obs, obs[:n]]), th.cat([draws, draws[:n]]), n, n)
    assert module.per_state_dv(model, old, batch) == 0.0
    # shift the new policy's mean by one standard deviation: KL = 1/2, and a0 drawn from it
    with th.no_grad():
        model.policy.action_net.bias += std
    shifted = th.cat([draws[:n] + std, draws[n:]])
    batch = DiscBatch(th.cat([obs, obs[:n]]), th.cat([shifted, shifted[:n]]), n, n)
    value = module.per_state_dv(model, old, batch)
    assert abs(value - 0.5) < 0.05
    # with disc_action_scale="policy_std" the batch holds the scaled actions, and the reference undoes the scale
    model._disc_action_std = th.tensor([0.25])
    scaled = DiscBatch(batch.obs, batch.rep / 0.25, n, n)
    assert abs(module.per_state_dv(model, old, scaled) - value) < 1e-5
