"""
Agent-steps per second: the batched step-size engine against one SB3 REINFORCE process on the same env and policy.

Both sides train REINFORCE with Adam at a step size of 1e-8, so that every policy stays at its random start and both
see the same episode-length distribution (the regime of the many agents whose step size is too small to learn).
Each measurement is its own subprocess with one torch thread; within a pair SB3 runs first, then the engine, and the
speed-up is taken within the pair.

    python benchmarks/batched_speed.py --pairs 5

Prints, per policy x approximator, both rates and the median speed-up with its min and max.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time
from typing import Any

CONFIGS = [("softmax", "linear"), ("softmax", "mlp"), ("squashed_gaussian", "linear"), ("squashed_gaussian", "mlp")]


def sb3_rate(policy: str, approximator: str, steps: int) -> float:
    """:return: Environment steps per second of SB3 REINFORCE (50 episodes per update)"""
    import gymnasium as gym
    import torch as th

    th.set_num_threads(1)
    from sb3_ppodice.stepsize.envs import TWO_GOAL_DISCRETE_ID, TWO_GOAL_ID, TileCodingWrapper
    from sb3_ppodice.stepsize.reinforce import REINFORCE

    env = gym.make(TWO_GOAL_DISCRETE_ID if policy == "softmax" else TWO_GOAL_ID)
    kwargs: dict[str, Any] = {"net_arch": [32, 32], "activation_fn": th.nn.ReLU}
    if approximator == "linear":
        env, kwargs = TileCodingWrapper(env), {"net_arch": []}
    model = REINFORCE(
        "MlpPolicy" if policy == "softmax" else "SquashedMlpPolicy",
        env,
        learning_rate=1e-8,
        n_episodes=50,
        optimizer="adam",
        policy_kwargs=kwargs,
        seed=0,
        device="cpu",
    )
    start = time.perf_counter()
    model.learn(steps)
    return model.num_timesteps / (time.perf_counter() - start)


def batched_rate(policy: str, approximator: str, n_agents: int, iterations: int) -> float:
    """:return: Agent-steps per second of the batched engine (``n_agents`` agents, 50 episodes per iteration)"""
    import torch as th

    th.set_num_threads(1)
    from sb3_ppodice.stepsize.batched.engine import PanelConfig, agent_seeds, train_panel
    from sb3_ppodice.stepsize.batched.policies import Policy

    config = PanelConfig(
        Policy(policy, approximator), "adam", (1e-8,) * n_agents, agent_seeds(0, n_agents), max_iterations=iterations
    )
    result = train_panel(config)
    return result.agent_steps / result.wall_s


def _child(args: list[str], iterations: int) -> float:
    command = [sys.executable, __file__, "--iterations", str(iterations), "--child", *args]
    out = subprocess.run(command, check=True, capture_output=True, text=True)
    return float(json.loads(out.stdout.strip().splitlines()[-1])["rate"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--sb3-steps", type=int, default=20_000, help="SB3 REINFORCE steps per measurement")
    parser.add_argument("--agents", type=int, default=800, help="agents of the batched engine")
    parser.add_argument("--iterations", type=int, default=2, help="iterations of the batched engine")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        side, policy, approximator, size = args.child
        if side == "sb3":
            rate = sb3_rate(policy, approximator, int(size))
        else:
            rate = batched_rate(policy, approximator, int(size), args.iterations)
        print(json.dumps({"rate": rate}))
        return
    print(
        f"{args.pairs} pairs; SB3 REINFORCE {args.sb3_steps} steps, batched engine {args.agents} agents x"
        f" {args.iterations} iterations"
    )
    print("policy              approx   SB3 steps/s (median)  batched agent-steps/s (median)  speed-up median [min, max]")
    for policy, approximator in CONFIGS:
        sb3, batched, ratios = [], [], []
        for _ in range(args.pairs):
            sb3.append(_child(["sb3", policy, approximator, str(args.sb3_steps)], args.iterations))
            batched.append(_child(["batched", policy, approximator, str(args.agents)], args.iterations))
            ratios.append(batched[-1] / sb3[-1])
        print(
            f"{policy:<19} {approximator:<8} {statistics.median(sb3):>20,.0f}  {statistics.median(batched):>30,.0f}"
            f"  {statistics.median(ratios):>8.0f}x [{min(ratios):.0f}, {max(ratios):.0f}]",
            flush=True,
        )


if __name__ == "__main__":
    main()
