"""benchmarks/estimate_convergence.py's pieces: the held-out split keeps each transition's three rows together, and
the closed-form reference is the DV estimate of the policies' own log-ratio (0 when the policy has not moved)."""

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
    odd = module.rows_of(batch, 1)
    assert (odd.n0, odd.n) == (2, 2)
    assert odd.obs.flatten().tolist() == [1, 3, 6, 8, 11, 13]
    assert th.equal(odd.rep, odd.obs)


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
    assert abs(module.per_state_dv(model, old, batch) - 0.5) < 0.05
