"""
Wall-time cost of PPODICE over PPO on an Atari game with the paper's Atari settings (8 envs x 128 steps, 4 epochs,
minibatch 256, CnnPolicy, one torch thread), per discriminator design.

Each run is its own subprocess; within a pair the configurations run in turn and the ratios are taken within it.

    python benchmarks/atari_overhead.py --pairs 5 --steps 4096
    python benchmarks/atari_overhead.py --device cuda   # on a machine with a GPU

Configurations: ``ppo``; ``own_cnn`` (the authors' design: the discriminator's own Nature CNN, ``disc_input=
"observation"``) and ``policy_features`` (an MLP on the policy's detached features), both at K = 1 and at K = 5,
with the joint estimate; ``policy_features K=1 chain``: the chain rule.

    python benchmarks/atari_overhead.py --pairs 5 --steps 4096 --configs ppo "policy_features K=1" "policy_features K=1 chain"
Prints the median ratio to PPO with its min and max, and the steps per second.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

JOINT = {"divergence_estimator": "joint"}
CONFIGS: dict[str, dict[str, Any]] = {
    "ppo": {},
    "own_cnn K=1": {"disc_input": "observation", "n_disc_steps": 1, **JOINT},
    "policy_features K=1": {"disc_input": "policy_features", "n_disc_steps": 1, **JOINT},
    "own_cnn K=5": {"disc_input": "observation", "n_disc_steps": 5, **JOINT},
    "policy_features K=5": {"disc_input": "policy_features", "n_disc_steps": 5, **JOINT},
    "policy_features K=1 chain": {"disc_input": "policy_features", "n_disc_steps": 1, "divergence_estimator": "chain"},
}
SETTINGS = dict(n_steps=128, batch_size=256, n_epochs=4, learning_rate=2.5e-4, clip_range=0.1, ent_coef=0.01, vf_coef=0.25)


def worker(name: str, steps: int, seed: int, env_id: str, device: str) -> dict[str, float]:
    """Train once; return the wall time (seconds, model construction included)."""
    import ale_py
    import gymnasium as gym
    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    from sb3_ppodice import PPODICE

    th.set_num_threads(1)
    gym.register_envs(ale_py)
    env = VecFrameStack(make_atari_env(env_id, n_envs=8, seed=seed), n_stack=4)
    start = time.perf_counter()
    if name == "ppo":
        model: Any = PPO("CnnPolicy", env, seed=seed, device=device, **SETTINGS)
    else:
        model = PPODICE("CnnPolicy", env, seed=seed, device=device, **SETTINGS, **CONFIGS[name])
    model.learn(steps)
    return {"total": time.perf_counter() - start}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--steps", type=int, default=4096)
    parser.add_argument("--env", default="BreakoutNoFrameskip-v4")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker, args.steps, args.seed, args.env, args.device)))
        return
    names = ["ppo", *[c for c in args.configs if c != "ppo"]]
    print(f"load average before: {os.getloadavg()}", flush=True)
    runs: dict[str, list[float]] = {name: [] for name in names}
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    for pair in range(args.pairs):
        for name in names:
            cmd = [sys.executable, __file__, "--worker", name, "--steps", str(args.steps), "--seed", str(pair)]
            cmd += ["--env", args.env, "--device", args.device]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
            runs[name].append(json.loads(out.strip().splitlines()[-1])["total"])
        print(f"pair {pair}: " + ", ".join(f"{name} {times[-1]:.1f}s" for name, times in runs.items()), flush=True)
    print(f"load average after: {os.getloadavg()}")
    print(f"\n{args.env}, {args.steps} steps, {args.pairs} pairs, device {args.device}, one torch thread")
    ppo = runs["ppo"]
    print(f"PPO: {args.steps / statistics.median(ppo):.1f} steps/s")
    for name in names[1:]:
        ratios = [t / p for t, p in zip(runs[name], ppo)]
        print(
            f"{name}: ratio median {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max {max(ratios):.2f}); "
            f"{args.steps / statistics.median(runs[name]):.1f} steps/s"
        )


if __name__ == "__main__":
    main()
