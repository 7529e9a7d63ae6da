"""
The discriminator's health on a short Atari run: PPODICE at its defaults for image observations (``disc_input=
"auto"``, an MLP on the policy's detached CNN features) or with the authors' separate Nature CNN, the paper's
Atari settings (8 envs x 128 steps, 4 epochs, minibatch 256, lr 2.5e-4, clip 0.1), one torch thread.

    python benchmarks/atari_health.py --steps 50000 --out benchmarks/results/atari_health/policy_features.csv
    python benchmarks/atari_health.py --steps 50000 --disc-input observation \\
        --out benchmarks/results/atari_health/own_cnn.csv
    python benchmarks/atari_health.py --steps 50000 --divergence-estimator chain \\
        --out benchmarks/results/atari_health/policy_features_chain.csv

The default estimator is the joint one; ``--divergence-estimator chain`` (or ``auto``) runs the chain rule
(``policy_features_chain.csv``).

Writes one row per update (the health keys, the divergence, lambda, PPO's approx_kl and entropy) and prints the
summary the image default's targets read: the median active fraction over the last 10 updates, the share of updates whose
held-out estimate is constant (|D| <= 1e-6), and the steps per second.
"""

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

KEYS = (
    "train/disc_active_fraction",
    "train/divergence_heldout",
    "train/divergence",
    "train/dice_lambda",
    "train/disc_recycled",
    "train/approx_kl",
    "train/entropy_loss",
    "train/clip_fraction",
)
SETTINGS = dict(n_steps=128, batch_size=256, n_epochs=4, learning_rate=2.5e-4, clip_range=0.1, ent_coef=0.01, vf_coef=0.25)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--env", default="BreakoutNoFrameskip-v4")
    parser.add_argument("--disc-input", default="auto", choices=["auto", "observation", "policy_features"])
    parser.add_argument("--disc-lr-factor", default="auto", help="PPODICE's disc_lr_factor: auto (default) or a number")
    parser.add_argument(
        "--divergence-estimator", default="auto", choices=["auto", "joint", "chain"], help="PPODICE's (default: auto)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="the CSV file to write (one row per update)")
    args = parser.parse_args(argv)

    import ale_py
    import gymnasium as gym
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_ppodice import PPODICE

    th.set_num_threads(1)
    gym.register_envs(ale_py)
    rows: list[dict[str, Any]] = []

    class Rows(BaseCallback):
        """After each update's logs are recorded (at the next rollout's start), keep them."""

        def _on_rollout_start(self) -> None:
            values = self.model.logger.name_to_value
            if "train/divergence" in values:
                rows.append({"timesteps": self.num_timesteps, **{key: float(values[key]) for key in KEYS if key in values}})

        def _on_step(self) -> bool:
            return True

    env = VecFrameStack(make_atari_env(args.env, n_envs=8, seed=args.seed), n_stack=4)
    factor = args.disc_lr_factor if args.disc_lr_factor in ("auto", "per_sample") else float(args.disc_lr_factor)
    model = PPODICE(
        "CnnPolicy",
        env,
        seed=args.seed,
        device="cpu",
        disc_input=args.disc_input,
        disc_lr_factor=factor,
        divergence_estimator=args.divergence_estimator,
        **SETTINGS,
    )
    start = time.perf_counter()
    model.learn(args.steps, callback=Rows())
    seconds = time.perf_counter() - start
    frame = pd.DataFrame(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(args.out, index=False)
    held = frame["train/divergence_heldout"]
    print(f"{args.env}, {args.steps} steps, disc_input={args.disc_input} (resolved: {model.disc_input}), seed {args.seed}, "
          f"disc_lr_factor={args.disc_lr_factor} (c = {model.disc_lr_factor_value:.4g}), "
          f"divergence_estimator={args.divergence_estimator} (resolved: {model.divergence_estimator})")  # fmt: skip
    print(f"rows: {args.out}")
    print(f"load average at the end: {os.getloadavg()}; {args.steps / seconds:.1f} steps/s; {len(frame)} updates")
    print(f"active fraction: median over the last 10 updates {frame['train/disc_active_fraction'].tail(10).median():.2f}, "
          f"minimum over the run {frame['train/disc_active_fraction'].min():.2f}")  # fmt: skip
    low, high = np.percentile(held, [5, 95])
    print(f"held-out estimate: constant (|D| <= 1e-6) in {float((held.abs() <= 1e-6).mean()):.1%} of updates; median "
          f"{held.median():.4f}, 5th-95th percentile {low:.4f} to {high:.4f}")  # fmt: skip
    print(f"divergence after an update: median {frame['train/divergence'].median():.4f}; lambda median "
          f"{frame['train/dice_lambda'].median():.3f}; approx_kl median {frame['train/approx_kl'].median():.4f}")  # fmt: skip


if __name__ == "__main__":
    main()
