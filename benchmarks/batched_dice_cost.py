"""
What PPODICE's regulariser costs on the batched engine: agent-steps per second of a PPODICE panel against the same
panel under the engine's PPO (same agents, step sizes, seeds and episodes budget), softmax x linear / MLP x Adam.

Each measurement is its own subprocess with one torch thread; within a round PPO runs first, then PPODICE with each
divergence estimator asked for (the joint estimate, PPODICE's default, and the chain rule), and each ratio of wall
times per agent-step is taken against the PPO run of its round.

    python benchmarks/batched_dice_cost.py --pairs 5
    python benchmarks/batched_dice_cost.py --pairs 5 --estimators joint      # the joint estimate only

Prints, per approximator and estimator, both rates and the median ratio (PPODICE's time per agent-step over PPO's)
with its min and max.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time


def rate(algorithm: str, approximator: str, n_agents: int, iterations: int, estimator: str = "joint") -> float:
    """:return: Agent-steps per second of one panel (step sizes log-spaced in [1e-4, 1e-1], 50 episodes)"""
    import numpy as np
    import torch as th

    th.set_num_threads(1)
    from sb3_ppodice.stepsize.batched.dice_settings import DiceSettings
    from sb3_ppodice.stepsize.batched.engine import PanelConfig, agent_seeds, train_panel
    from sb3_ppodice.stepsize.batched.policies import Policy

    sizes = tuple(float(x) for x in np.geomspace(1e-4, 1e-1, n_agents))
    config = PanelConfig(
        Policy("softmax", approximator, baseline=True),
        "adam",
        sizes,
        agent_seeds(0, n_agents),
        algorithm=algorithm,
        n_episodes=50,
        max_iterations=iterations,
        dice=DiceSettings(divergence_estimator=estimator),
    )
    started = time.perf_counter()
    result = train_panel(config)
    return result.agent_steps / (time.perf_counter() - started)


def _measure(algorithm: str, approximator: str, n_agents: int, iterations: int, estimator: str = "joint") -> float:
    command = [sys.executable, __file__, "--one", algorithm, approximator, str(n_agents), str(iterations), estimator]
    out = subprocess.run(command, check=True, capture_output=True, text=True, env=None).stdout
    return float(json.loads(out.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--agents", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--approximators", nargs="+", default=["linear", "mlp"], choices=["linear", "mlp"])
    parser.add_argument("--estimators", nargs="+", default=["joint", "chain"], choices=["joint", "chain"])
    one = ("ALGORITHM", "APPROXIMATOR", "AGENTS", "ITERATIONS", "ESTIMATOR")
    parser.add_argument("--one", nargs=5, metavar=one, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pairs < 1 or args.agents < 1 or args.iterations < 1:
        parser.error(f"--pairs={args.pairs}, --agents={args.agents}, --iterations={args.iterations}: each must be >= 1")
    if args.one:  # one measurement, in the subprocess of _measure
        algorithm, approximator, n_agents, iterations, estimator = args.one
        print(json.dumps(rate(algorithm, approximator, int(n_agents), int(iterations), estimator)))
        return
    header = "| approximator | estimator | PPO agent-steps/s (median) | PPODICE agent-steps/s (median) | PPODICE / PPO time:"
    print(header + " median | min | max |")
    print("|---|---|---|---|---|---|---|")
    for approximator in args.approximators:
        ppo: list[float] = []
        dice: dict[str, list[float]] = {estimator: [] for estimator in args.estimators}
        for _ in range(args.pairs):
            ppo.append(_measure("ppo", approximator, args.agents, args.iterations))
            for estimator in args.estimators:
                dice[estimator].append(_measure("ppodice", approximator, args.agents, args.iterations, estimator))
        for estimator, rates in dice.items():
            ratios = [mine / theirs for mine, theirs in zip(ppo, rates)]
            print(
                f"| {approximator} | {estimator} | {statistics.median(ppo):,.0f} | {statistics.median(rates):,.0f} |"
                f" **{statistics.median(ratios):.2f}** | {min(ratios):.2f} | {max(ratios):.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
