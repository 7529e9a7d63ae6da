"""
Is PPODICE's divergence estimate calibrated? Against the exact divergence, on the batched engine's discrete
two-goal world, where the visitation distributions of every policy can be computed exactly
(:mod:`sb3_ppodice.stepsize.batched.exact`).

Agents (softmax policies, PPO's study settings, PPODICE's regulariser at its defaults or with a fixed lambda) train
for ``--iterations`` iterations; after every update the engine's estimate over the iteration (what the target mode
follows) is set beside the exact estimand ``KL(d_new pi_new || rho pi_old)`` between the policies before and after
that update, its two parts (the state shift and the policy's own change), its value with no update (the offset of
using rollout states as the visitation distribution) and the held-out estimate before the update.

    python benchmarks/calibration_exact.py --seeds 2 --iterations 10 --out benchmarks/results/calibration_exact/target.csv
    python benchmarks/calibration_exact.py --seeds 2 --iterations 10 --dice-lambda 0 \
        --step-budget 15 --out benchmarks/results/calibration_exact/monitor_budget15.csv

Each command writes one row per agent and update, then prints the summary table. With a fixed lambda of 0 the
policies follow PPO bit for bit whatever the discriminator, so runs with different discriminator settings estimate
the same updates.
"""

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch as th
from scipy import stats

from sb3_ppodice.stepsize.batched.dice import DiceRegularizer, DiceSettings, DiceState
from sb3_ppodice.stepsize.batched.engine import agent_seeds, init_agents
from sb3_ppodice.stepsize.batched.exact import exact_divergence, lattice
from sb3_ppodice.stepsize.batched.optim import BatchedOptimizer
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.ppo import PPOSettings, ppo_update
from sb3_ppodice.stepsize.batched.rollout import collect, draw_noise
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld


def run(approximator: str, optimizer: str, step_sizes: list[float], n_seeds: int, iterations: int, n_episodes: int,
        settings: DiceSettings, seed: int) -> pd.DataFrame:  # fmt: skip
    """:return: One row per agent and update"""
    policy = Policy("softmax", approximator, baseline=True)
    world = TwoGoalWorld(True)
    states = lattice(world)
    sizes = [size for size in step_sizes for _ in range(n_seeds)]
    seeds = agent_seeds(seed, len(sizes))
    params, generators = init_agents(policy, seeds)
    optim = BatchedOptimizer(optimizer, th.tensor(sizes, dtype=th.float64), params)
    dice = DiceState.start(policy, settings, seeds)
    rows = []
    for iteration in range(1, iterations + 1):
        episodes = collect(policy, world, params, draw_noise(policy, generators, n_episodes, world.max_steps))
        before = {key: value.clone() for key, value in params.items()}
        regularizer = DiceRegularizer(policy, dice, settings, n_epochs=10, batch_size=64)
        log = ppo_update(policy, params, optim, episodes, generators, PPOSettings(), regularizer=regularizer)
        assert log is not None
        exact = exact_divergence(policy, before, params, states, settings.gamma)
        truncated = (~episodes.terminated).to(th.float64).mean(dim=1) if episodes.terminated is not None else None
        for agent in range(len(sizes)):
            rows.append(
                {
                    "approximator": approximator,
                    "optimizer": optimizer,
                    "step_size": sizes[agent],
                    "agent": agent,
                    "iteration": iteration,
                    "mean_return": float(episodes.returns[agent].mean()),
                    "truncated_fraction": float(truncated[agent]) if truncated is not None else float("nan"),
                    "estimate": float(log.divergence[agent]),
                    "minibatch_estimate": float(log.minibatch_divergence[agent]),
                    "heldout": float(log.heldout[agent]),
                    "dice_lambda": float(log.lam[agent]),
                    "exact_kl": float(exact.kl[agent]),
                    "exact_state_kl": float(exact.state_kl[agent]),
                    "exact_policy_kl": float(exact.policy_kl[agent]),
                    "exact_rollout_policy_kl": float(exact.rollout_policy_kl[agent]),
                    "exact_baseline": float(exact.baseline[agent]),
                }
            )
    return pd.DataFrame(rows)


def summary(rows: pd.DataFrame) -> str:
    """:return: The markdown table, one line per approximator and band of the exact divergence"""
    lines = [
        "| approximator | exact KL band | updates | exact KL: median | estimate: median"
        " | estimate / exact: median (10th-90th pct) | Spearman rho | state shift share of the exact KL"
        " | held-out estimate before the update: median (10th-90th) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    bands = [(0.0, 0.01), (0.01, 0.1), (0.1, 1.0), (1.0, np.inf)]
    for approximator, part in rows.groupby("approximator", sort=False):
        infinite = part[~np.isfinite(part["exact_kl"])]
        if len(infinite):
            lines.append(
                f"| {approximator} | infinite (the new policy visits what the old one cannot) | {len(infinite)} | inf"
                f" | {infinite['estimate'].median():.4f} | 0 | - | - | {infinite['heldout'].median():+.4f} |"
            )
        part = part[np.isfinite(part["estimate"]) & np.isfinite(part["exact_kl"])]
        for low, high in [(0.0, np.inf), *bands]:
            cell = part[(part["exact_kl"] >= low) & (part["exact_kl"] < high)]
            if cell.empty:
                continue
            ratio = cell["estimate"] / cell["exact_kl"]
            rho = stats.spearmanr(cell["estimate"], cell["exact_kl"]).statistic if len(cell) > 2 else float("nan")
            share = (cell["exact_state_kl"] / cell["exact_kl"]).median()
            band = "all finite" if high == np.inf and low == 0 else f"[{low:g}, {high:g})"
            held = cell["heldout"]
            lines.append(
                f"| {approximator} | {band} | {len(cell)} | {cell['exact_kl'].median():.4f} | {cell['estimate'].median():.4f}"
                f" | {ratio.median():.2f} ({ratio.quantile(0.1):.2f}-{ratio.quantile(0.9):.2f}) | {rho:.2f} | {share:.2f}"
                f" | {held.median():+.4f} ({held.quantile(0.1):+.4f} to {held.quantile(0.9):+.4f}) |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--approximators", nargs="+", default=["linear", "mlp"], choices=["linear", "mlp"])
    parser.add_argument("--optimizer", default="adam", choices=["sgd", "rmsprop", "adam"])
    parser.add_argument("--step-sizes", nargs="+", type=float, default=[1e-3, 3e-3, 1e-2, 3e-2, 1e-1, 3e-1])
    parser.add_argument("--seeds", type=int, default=4, help="agents per step size")
    parser.add_argument("--iterations", type=int, default=12)
    parser.add_argument("--n-episodes", type=int, default=50)
    parser.add_argument("--dice-lambda", default="target", help="'target' or a fixed float >= 0")
    parser.add_argument("--step-budget", type=float, default=None, help="the discriminator's budget (default PPODICE's)")
    parser.add_argument("--n-disc-steps", type=int, default=1, help="K")
    parser.add_argument(
        "--disc-gamma", type=float, default=None, help="the divergence's discount, for the estimate and the exact estimand"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="CSV of the rows")
    args = parser.parse_args()
    if args.out.exists() and args.out.is_dir():
        parser.error(f"--out {args.out} is a folder: give a CSV file")
    lam = args.dice_lambda if args.dice_lambda == "target" else float(args.dice_lambda)
    th.set_num_threads(1)
    overrides: dict = {} if args.step_budget is None else {"step_budget": args.step_budget}
    if args.disc_gamma is not None:
        overrides["gamma"] = args.disc_gamma
    settings = DiceSettings(dice_lambda=lam, n_disc_steps=args.n_disc_steps, **overrides)
    started = time.perf_counter()
    frames = [
        run(approximator, args.optimizer, args.step_sizes, args.seeds, args.iterations, args.n_episodes, settings, args.seed)
        for approximator in args.approximators
    ]
    rows = pd.concat(frames, ignore_index=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    rows.to_csv(args.out, index=False)
    print(f"{len(rows)} updates in {time.perf_counter() - started:.0f} s; rows: {args.out}")
    print(summary(rows))


if __name__ == "__main__":
    main()
