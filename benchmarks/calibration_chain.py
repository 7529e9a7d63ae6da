"""
Do PPODICE's two estimators measure the divergence of an update? Against the exact divergence, on the step-size
study's discrete two-goal world (``sb3_ppodice/TwoGoalDiscrete-v0``), where the visitation distributions of any policy
on its 413 reachable states can be computed exactly (:mod:`sb3_ppodice.stepsize.batched.exact`).

``sb3_ppodice.PPODICE`` itself (an SB3 MlpPolicy on the raw position) trains with ``dice_lambda=0``, so its updates
are PPO's bit for bit whatever the estimator: the joint estimate (the paper's, ``divergence_estimator="joint"``) and
the chain rule's (``"chain"``) estimate the same updates, seed by seed. After each update the script sets beside the
exact estimand ``KL(d_new pi_new || rho pi_old)`` and its parts (the state shift ``KL(d_new || rho)`` and the policy's
own change ``E_{d_new} KL(pi_new || pi_old)``) what each estimator logged for it (``train/divergence``; the chain
rule's two parts), PPO's ``approx_kl`` and the held-out estimate before the update.

    python benchmarks/calibration_chain.py --seeds 2 --updates 10 --out benchmarks/results/calibration_chain/rows.csv
    python benchmarks/calibration_chain.py --seeds 2 --updates 10 --budget 10 \
        --out benchmarks/results/calibration_chain/budget10.csv

It writes one row per estimator, learning rate, seed and update; ``python -m devtools.docs.chain`` turns the committed
rows into the table of docs/defaults.md ("The chain rule"). ``--budget`` scales
the discriminator's step budget (``disc_lr_factor="auto"``'s c) by a factor.
"""

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch as th

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.settings import auto_disc_lr_factor
from sb3_ppodice.registration import TWO_GOAL_DISCRETE_ID, register_envs
from sb3_ppodice.stepsize.batched.exact import Lattice, exact_divergence_of, lattice
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld

ESTIMATORS = ("joint", "chain")


class _Measured(PPODICE):
    """PPODICE that keeps, per update, its policy's log-probabilities on the lattice before and after the update."""

    lattice_obs: th.Tensor
    pairs: list[tuple[th.Tensor, th.Tensor, dict[str, float]]]

    def _lattice_log_probs(self) -> th.Tensor:
        with th.no_grad():
            logits = self.policy.get_distribution(self.lattice_obs).distribution.logits
        return th.log_softmax(logits.to(th.float64), dim=-1)[None]

    def train(self) -> None:
        before = self._lattice_log_probs()
        super().train()
        logged = {k: float(v) for k, v in self.logger.name_to_value.items() if k.startswith("train/")}
        self.pairs.append((before, self._lattice_log_probs(), logged))


def run(
    estimator: str, learning_rate: float, seed: int, updates: int, n_steps: int, states: Lattice, budget: float = 1.0
) -> list[dict[str, Any]]:
    """One model's updates, with the exact divergence of each (``budget``: a factor on the auto step budget)."""
    c = budget * auto_disc_lr_factor(learning_rate, 10, 1, -(-n_steps // 64))
    model = _Measured(
        "MlpPolicy",
        TWO_GOAL_DISCRETE_ID,
        learning_rate=learning_rate,
        n_steps=n_steps,
        batch_size=64,
        n_epochs=10,
        gamma=0.99,
        dice_lambda=0.0,
        divergence_estimator=estimator,
        disc_lr_factor="auto" if budget == 1.0 else c,
        seed=seed,
        device="cpu",
        _init_setup_model=False,
    )
    model.lattice_obs, model.pairs = states.positions.to(th.float32), []
    model._setup_model()
    model.learn(updates * n_steps)
    rows = []
    for update, (before, after, logged) in enumerate(model.pairs):
        exact = exact_divergence_of(before, after, states, 0.99)
        rows.append(
            {
                "estimator": estimator,
                "budget": budget,
                "learning_rate": learning_rate,
                "seed": seed,
                "update": update,
                "estimand": float(exact.kl[0]),
                "state_shift": float(exact.state_kl[0]),
                "policy_change": float(exact.policy_kl[0]),
                "offset": float(exact.baseline[0]),
                "estimate": logged["train/divergence"],
                "estimate_state": logged.get("train/divergence_state", float("nan")),
                "estimate_policy": logged.get("train/policy_kl", float("nan")),
                "approx_kl": logged["train/approx_kl"],
                "heldout": logged["train/divergence_heldout"],
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--updates", type=int, default=15)
    parser.add_argument("--n-steps", type=int, default=1024)
    parser.add_argument("--learning-rates", type=float, nargs="+", default=[3e-4, 3e-3, 1e-2])
    parser.add_argument("--budget", type=float, default=1.0, help="factor on the discriminator's auto step budget")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    register_envs()
    states = lattice(TwoGoalWorld(True))
    rows: list[dict[str, Any]] = []
    start = time.time()
    for learning_rate in args.learning_rates:
        for seed in range(args.seeds):
            for estimator in ESTIMATORS:
                rows.extend(run(estimator, learning_rate, seed, args.updates, args.n_steps, states, args.budget))
    table = pd.DataFrame(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False)
    print(f"{len(table)} rows in {time.time() - start:.0f} s: {args.out}; the table: python -m devtools.docs.chain")
    # the two estimators saw the same updates (dice_lambda=0 is PPO bit for bit)
    joint, chain = (table[table["estimator"] == e].reset_index(drop=True) for e in ESTIMATORS)
    assert np.allclose(joint["estimand"], chain["estimand"]), "the estimators' runs took different updates"


if __name__ == "__main__":
    main()
