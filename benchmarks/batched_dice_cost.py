"""
What PPODICE's regulariser costs on the batched engine: agent-steps per second of a PPODICE panel against the same
panel under the engine's PPO (same agents, step sizes, seeds and episodes budget), softmax x linear / MLP x Adam.

Each measurement is its own subprocess with one torch thread; within a pair PPO runs first, then PPODICE, and the
ratio of their wall times per agent-step is taken within the pair.

    python benchmarks/batched_dice_cost.py --pairs 5

Prints, per approximator, both rates and the median ratio (PPODICE's time per agent-step over PPO's) with its min
and max.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time


def rate(algorithm: str, approximator: str, n_agents: int, iterations: int) -> float:
    """:return: Agent-steps per second of one panel (step sizes log-spaced in [1e-4, 1e-1], 50 episodes)"""
    import numpy as np
    import torch as th

    th.set_num_threads(1)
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
    )
    started = time.perf_counter()
    result = train_panel(config)
    return result.agent_steps / (time.perf_counter() - started)


def _measure(algorithm: str, approximator: str, n_agents: int, iterations: int) -> float:
    command = [sys.executable, __file__, "--one", algorithm, approximator, str(n_agents), str(iterations)]
    out = subprocess.run(command, check=True, capture_output=True, text=True, env=None).stdout
    return float(json.loads(out.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--agents", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--approximators", nargs="+", default=["linear", "mlp"], choices=["linear", "mlp"])
    one = ("ALGORITHM", "APPROXIMATOR", "AGENTS", "ITERATIONS")
    parser.add_argument("--one", nargs=4, metavar=one, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:  # one measurement, in the subprocess of _measure
        algorithm, approximator, n_agents, iterations = args.one
        print(json.dumps(rate(algorithm, approximator, int(n_agents), int(iterations))))
        return
    header = "| approximator | PPO agent-steps/s (median) | PPODICE agent-steps/s (median) | PPODICE / PPO time: median"
    print(header + " | min | max |")
    print("|---|---|---|---|---|---|")
    for approximator in args.approximators:
        ppo, dice, ratios = [], [], []
        for _ in range(args.pairs):
            ppo.append(_measure("ppo", approximator, args.agents, args.iterations))
            dice.append(_measure("ppodice", approximator, args.agents, args.iterations))
            ratios.append(ppo[-1] / dice[-1])
        print(
            f"| {approximator} | {statistics.median(ppo):,.0f} | {statistics.median(dice):,.0f} |"
            f" **{statistics.median(ratios):.2f}** | {min(ratios):.2f} | {max(ratios):.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
