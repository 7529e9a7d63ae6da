"""
Is the divergence estimate short of the step because the discriminator has too few steps, or because it cannot
represent the change? From a saved model mid-training, one PPO-DICE update is made as training makes it; then,
with the policy frozen at its new parameters, the discriminator alone takes many more Adam steps on the same
rollout's first half (full-batch: its three blocks s0, s and s', ``a0`` and ``a'`` drawn once), and the estimate
on that half and on the second (held out) is recorded along the way, beside PPO's ``approx_kl`` of the update.

    python benchmarks/estimate_convergence.py --model run/checkpoint-401408/model.zip \
        --vecnormalize run/checkpoint-401408/vecnormalize.pkl --env Hopper-v5 --steps 20000

Prints one row per checkpoint of the extra steps: steps, the estimate, and its ratio to ``approx_kl``; ``--out``
appends them to a CSV. The learning rate of the extra steps is the discriminator's own at that point of training
(``--lr-factor`` multiplies it).
"""

from __future__ import annotations

import argparse
import copy
import csv
import sys
from pathlib import Path

import gymnasium as gym
import torch as th
import yaml
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.discriminator import DiscBatch
from sb3_ppodice.ppodice.divergences import divergence_estimate

CHECKPOINTS = (0, 100, 300, 1_000, 2_000, 3_000, 5_000, 10_000, 30_000, 100_000)


def rows_of(batch: DiscBatch, half: int) -> DiscBatch:
    """
    The transitions of one contiguous half of the rollout (0: the first, 1: the second), the same rows of each of the
    three blocks (initial states = rollout states). Contiguous, so that only the one transition at the boundary
    shares a state with the other half (every other transition's s' would be a state of the other half).
    """
    assert batch.n0 == batch.n, "needs initial_states='rollout' (s0 = s)"
    n = batch.n
    index = th.arange(0, n // 2) if half == 0 else th.arange(n // 2, n)
    rows = th.cat([index, n + index, 2 * n + index])
    return DiscBatch(batch.obs[rows], batch.rep[rows], len(index), len(index))


def per_state_dv(model: PPODICE, old_policy: th.nn.Module, batch: DiscBatch) -> float:
    """
    The DV estimate at gamma 0 on ``batch`` with ``g = log pi_new(a|s) - log pi_old(a|s)`` in closed form: what a
    discriminator that had learnt the policy's own change exactly would give, ``E_s KL(pi_new || pi_old)`` up to
    sampling noise.
    """
    n = batch.n
    obs, rep = batch.obs[: 2 * n], batch.rep[: 2 * n]  # the s0 block (a0 ~ pi_new) and the s block (a ~ pi_old)
    actions = rep if model._disc_action_std is None else rep * model._disc_action_std
    with th.no_grad():
        new = model.policy.get_distribution(obs).log_prob(actions)
        old = old_policy.get_distribution(obs).log_prob(actions)
    g = new - old
    return float(divergence_estimate("kl", g[:n], g[n:], th.zeros(n), 0.0))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--vecnormalize", default=None)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=10_000, help="extra discriminator steps after the update")
    parser.add_argument("--lr-factor", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="ATTR=VALUE", help="a model attribute (YAML value)")
    parser.add_argument("--disc-gamma", type=float, default=None, help="the divergence's discount for the extra steps")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.steps < 1 or not args.lr_factor > 0:
        parser.error(f"--steps {args.steps} must be >= 1 and --lr-factor {args.lr_factor} > 0")
    th.set_num_threads(1)
    env = DummyVecEnv([lambda: gym.make(args.env)])
    if args.vecnormalize:
        env = VecNormalize.load(args.vecnormalize, env)
    model = PPODICE.load(args.model, env=env, device="cpu")
    if model.disc_input != "observation":
        parser.error(f"{args.model}: disc_input={model.disc_input!r}; the closed-form reference needs the observations")
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if not hasattr(model, key):
            parser.error(f"--set {item!r}: the model has no attribute {key!r}")
        if key == "disc_gamma":  # the trainer was built with the saved one: --disc-gamma sets what it reads
            parser.error(f"--set {item!r}: use --disc-gamma")
        overrides[key] = yaml.safe_load(value)
        setattr(model, key, overrides[key])
    model.set_random_seed(args.seed)
    # one rollout and one update, as learn() makes them (logger set up by learn's own setup)
    model._setup_learn(model.n_steps, reset_num_timesteps=False)
    callback = CallbackList([])
    callback.init_callback(model)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    old_policy = copy.deepcopy(model.policy)
    model.train()
    logged = dict(model.logger.name_to_value)
    approx_kl, after_update = float(logged["train/approx_kl"]), float(logged["train/divergence"])
    lr = float(model.disc_trainer.optimizer.param_groups[0]["lr"]) * args.lr_factor
    if args.disc_gamma is not None:  # from here on: the extra steps and every estimate below use it
        model.disc_trainer.gamma = overrides["disc_gamma"] = args.disc_gamma
    model.disc_trainer.set_learning_rate(lr)
    whole = model._rollout_batch(th.Generator().manual_seed(args.seed + 1))
    # the discriminator trains on the first half of the rollout and is read on the second too (held out)
    batch, heldout = (rows_of(whole, parity) for parity in (0, 1))
    closed_form = per_state_dv(model, old_policy, heldout)
    rows, done = [], 0
    print(
        f"{args.env} at {model.num_timesteps:,} steps; approx_kl {approx_kl:.4g}; estimate after the update"
        f" {after_update:.4g}; extra steps at lr {lr:.3g}; overrides {overrides}"
    )
    print(f"the DV estimate at gamma 0 with g = log pi_new / pi_old in closed form, held out: {closed_form:.4g}")
    for target in [c for c in CHECKPOINTS if c <= args.steps] + ([args.steps] if args.steps not in CHECKPOINTS else []):
        if target > done:
            model.disc_trainer.train_steps(batch, target - done)
            done = target
        estimate = float(model.disc_trainer.estimate(batch, need_rep_grad=False).estimate)
        held = float(model.disc_trainer.estimate(heldout, need_rep_grad=False).estimate)
        health = model.disc_trainer.health(batch)
        row = {
            "closed_form_gamma0": closed_form,
            "steps": done,
            "estimate": estimate,
            "heldout": held,
            "heldout_ratio": held / approx_kl,
            "active": health.active_fraction,
        }
        setting = {"disc_gamma": model.disc_trainer.gamma, "disc_action_scale": model.disc_action_scale}
        rows.append({"timesteps": model.num_timesteps, "approx_kl": approx_kl, **setting, **row})
        print(
            f"steps {done:>7,}  estimate (trained on) {estimate:.4g}  held out {held:.4g}  held out / approx_kl"
            f" {held / approx_kl:.3g}  active {health.active_fraction:.2f}"
        )
    if args.out:
        path = Path(args.out)
        new = not path.exists()
        with path.open("a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=list(rows[0]))
            if new:
                writer.writeheader()
            writer.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
