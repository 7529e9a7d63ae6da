"""benchmarks/calibration_chain.py's bookkeeping: both estimators see the same PPO updates (dice_lambda=0), the exact
estimand is taken between the policies before and after each update, and the chain rule's estimate is its two parts."""

import pytest
import torch as th

from experiments_helpers import load_script

from sb3_ppodice.registration import register_envs
from sb3_ppodice.stepsize.batched.exact import exact_divergence_of, lattice
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld


def test_both_estimators_measure_the_same_updates() -> None:
    module = load_script("calibration_chain")
    register_envs()
    states = lattice(TwoGoalWorld(True))
    joint = module.run("joint", 3e-3, 0, 2, 128, states)
    chain = module.run("chain", 3e-3, 0, 2, 128, states)
    assert [r["estimand"] for r in joint] == [r["estimand"] for r in chain]  # the same updates, bit for bit
    for row in chain:
        assert row["estimate"] == pytest.approx(row["estimate_state"] + row["estimate_policy"], rel=1e-6)
        assert row["estimand"] > row["offset"] >= 0  # an update moved the visitation distribution
    assert all(r["estimate_policy"] != r["estimate_policy"] for r in joint)  # NaN: the joint estimate has no parts


def test_the_exact_estimand_is_zero_without_a_change_of_policy() -> None:
    states = lattice(TwoGoalWorld(True))
    log_probs = th.log_softmax(th.randn(1, states.positions.shape[0], 9, generator=th.Generator().manual_seed(0)), -1)
    same = exact_divergence_of(log_probs.double(), log_probs.double(), states, 0.99)
    assert float(same.policy_kl[0]) == 0.0 and float(same.kl[0]) == pytest.approx(float(same.baseline[0]), rel=1e-6)
    moved = exact_divergence_of(log_probs.double(), (0.5 * log_probs).log_softmax(-1).double(), states, 0.99)
    assert float(moved.kl[0]) == pytest.approx(float(moved.state_kl[0] + moved.policy_kl[0]), rel=1e-6)  # the chain rule
