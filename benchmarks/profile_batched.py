"""
Where the batched step-size engine spends its time: cProfile of one short panel (adam, small step sizes, so episodes
run to the 200-step limit). Quoted in docs/stepsize_study.md.

    python benchmarks/profile_batched.py softmax mlp
    python benchmarks/profile_batched.py softmax linear --algorithm ppo --agents 100 --iterations 2
    python benchmarks/profile_batched.py softmax linear --algorithm ppodice --estimator chain --agents 100 --iterations 2
"""

import argparse
import cProfile
import pstats

import numpy as np
import torch as th

from sb3_ppodice.ppodice.settings import DIVERGENCE_ESTIMATORS
from sb3_ppodice.stepsize.batched.dice_settings import DiceSettings
from sb3_ppodice.stepsize.batched.engine import ALGORITHMS, PPO_FAMILY, PanelConfig, agent_seeds, train_panel
from sb3_ppodice.stepsize.batched.policies import APPROXIMATORS, POLICIES, Policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy", choices=POLICIES)
    parser.add_argument("approximator", choices=APPROXIMATORS)
    parser.add_argument("--agents", type=int, default=200)
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--algorithm", choices=ALGORITHMS, default="reinforce")
    parser.add_argument(
        "--estimator", choices=DIVERGENCE_ESTIMATORS, default="joint", help="PPODICE's divergence_estimator (ppodice only)"
    )
    args = parser.parse_args()
    if args.agents < 1 or args.iterations < 1:
        parser.error(f"--agents={args.agents}, --iterations={args.iterations}: both must be >= 1")
    if args.estimator != "joint" and args.algorithm != "ppodice":
        parser.error(f"--estimator={args.estimator} is PPODICE's: it needs --algorithm ppodice")
    th.set_num_threads(1)
    steps = tuple(float(x) for x in np.geomspace(1e-6, 1e-3, args.agents))
    policy = Policy(args.policy, args.approximator, baseline=args.algorithm in PPO_FAMILY)
    config = PanelConfig(
        policy,
        "adam",
        steps,
        agent_seeds(0, args.agents),
        max_iterations=args.iterations,
        algorithm=args.algorithm,
        dice=DiceSettings(divergence_estimator=args.estimator),
    )
    profile = cProfile.Profile()
    profile.enable()
    result = train_panel(config)
    profile.disable()
    seconds = pstats.Stats(profile).total_tt  # type: ignore[attr-defined]
    print(
        f"{args.algorithm}, {result.agent_steps:,} agent-steps in {seconds:.1f} s ({result.agent_steps / seconds:,.0f} per s)"
    )
    pstats.Stats(profile).sort_stats("tottime").print_stats(18)


if __name__ == "__main__":
    main()
