"""
Short-budget probes: small tasks whose best action PPO learns within a few updates, where a proximity term has
nothing to stabilise and should cost nothing.

The tasks are SB3's identity envs (the observation names the rewarded action; 100 steps per episode, so the
return is the number of right actions, at most 100): ``identity`` (Discrete(4)), ``identity_multidiscrete``
(MultiDiscrete([3, 3])) and ``identity_multibinary`` (MultiBinary(3)). Each run trains for ``--steps`` steps
(default 1,200: 12 updates of 100 steps, minibatch 50, 10 epochs, lr 3e-3, otherwise SB3's PPO defaults) and is
scored by 5 deterministic episodes; the table counts the seeds above ``--level`` and gives the median return, the
two-sided Mann-Whitney p-value against PPO's seeds and the difference of medians with its 95 % bootstrap CI.

    python benchmarks/short_budget.py --seeds 0 1 2 3 4 5
    python benchmarks/short_budget.py --variant ppodice_target=dice_lambda=target --seeds 0 1 2

A variant is ``NAME=KEY=VALUE[,KEY=VALUE...]`` of PPO-DICE overrides; ``ppo`` and ``ppodice`` (the defaults) always run.
"""

import argparse
import statistics
import sys
from typing import Any

import numpy as np
import yaml

TASKS = ("identity", "identity_multidiscrete", "identity_multibinary")
#: The PPO settings of every probe (the rest are SB3's PPO defaults)
PPO_SETTINGS: dict[str, Any] = {"n_steps": 100, "batch_size": 50, "n_epochs": 10, "learning_rate": 3e-3}
#: The default training budget of a probe
TIMESTEPS = 1200


def make_env(task: str) -> Any:
    """The task's env (100 steps per episode)."""
    from stable_baselines3.common.envs import IdentityEnv, IdentityEnvMultiBinary, IdentityEnvMultiDiscrete

    if task == "identity":
        return IdentityEnv(dim=4, ep_length=100)
    if task == "identity_multidiscrete":
        return IdentityEnvMultiDiscrete(dim=3, ep_length=100)
    if task == "identity_multibinary":
        return IdentityEnvMultiBinary(dim=3, ep_length=100)
    raise ValueError(f"task={task!r} is not a probe: use one of {TASKS}")


def make_model(algo: str, task: str, seed: int, overrides: dict[str, Any] | None = None) -> Any:
    """PPO or PPODICE (its defaults, then ``overrides``) on the task."""
    from stable_baselines3 import PPO

    from sb3_ppodice import PPODICE

    env = make_env(task)
    if algo == "ppo":
        return PPO("MlpPolicy", env, seed=seed, device="cpu", **PPO_SETTINGS)
    return PPODICE("MlpPolicy", env, seed=seed, device="cpu", **{**PPO_SETTINGS, **(overrides or {})})


def score(model: Any, task: str, n_episodes: int = 5) -> float:
    """Mean return of ``n_episodes`` deterministic episodes on a fresh env."""
    from stable_baselines3.common.evaluation import evaluate_policy

    env = make_env(task)
    env.reset(seed=12345)
    env.action_space.seed(12345)  # the identity envs draw their states from the action space: unseeded, scores vary run to run
    mean, _ = evaluate_policy(model, env, n_eval_episodes=n_episodes, deterministic=True)
    return float(mean)


def _median_difference_ci(scores: list[float], baseline: list[float], seed: int = 0) -> tuple[float, float]:
    """95 % percentile-bootstrap CI of ``median(scores) - median(baseline)``, each sample resampled on its own."""
    from scipy.stats import bootstrap

    result = bootstrap(
        (np.asarray(scores), np.asarray(baseline)),
        lambda a, b, axis: np.median(a, axis=axis) - np.median(b, axis=axis),
        method="percentile",
        n_resamples=2000,
        random_state=seed,
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def _variants(items: list[str]) -> dict[str, dict[str, Any]]:
    variants: dict[str, dict[str, Any]] = {"ppo": {}, "ppodice": {}}
    for item in items:
        name, _, assignments = item.partition("=")
        overrides = {}
        for assignment in filter(None, assignments.split(",")):
            key, _, value = assignment.partition("=")
            overrides[key] = yaml.safe_load(value)
        variants[name] = overrides
    return variants


def main(argv: list[str] | None = None) -> int:
    import torch as th
    from scipy.stats import mannwhitneyu

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    parser.add_argument("--steps", type=int, default=TIMESTEPS)
    parser.add_argument("--level", type=float, default=90.0, help="return level counted per seed")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=KEY=VALUE[,KEY=VALUE]")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    variants = _variants(args.variant)
    print(f"| task | {' | '.join(variants)} |")
    print(f"|---|{'---|' * len(variants)}")
    for task in args.tasks:
        cells = []
        baseline: list[float] = []
        for name, overrides in variants.items():
            scores = []
            for seed in args.seeds:
                model = make_model("ppo" if name == "ppo" else "ppodice", task, seed, overrides)
                model.learn(args.steps)
                scores.append(score(model, task))
            above = int(np.sum(np.asarray(scores) > args.level))
            cell = f"{above}/{len(scores)} (median {statistics.median(scores):.0f}"
            if name == "ppo":
                baseline = scores
            else:
                # two-sided Mann-Whitney U against PPO's seeds, and the difference of medians with its bootstrap CI
                low, high = _median_difference_ci(scores, baseline)
                cell += f", p = {mannwhitneyu(scores, baseline, alternative='two-sided').pvalue:.2f}"
                shift = statistics.median(scores) - statistics.median(baseline)
                cell += f", median - PPO's {shift:+.0f} [{low:+.0f}, {high:+.0f}]"
            cells.append(cell + ")")
        print(f"| {task} | {' | '.join(cells)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
