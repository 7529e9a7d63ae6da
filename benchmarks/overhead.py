"""
Wall-time overhead of PPODICE over PPO on Hopper-v5 (one env, one torch thread, same steps).

Each run is its own subprocess (so any one-off cost per process counts), runs alternate
PPO, PPODICE K=1, PPODICE K=5 within each pair, and the ratios are taken within a pair.

    python benchmarks/overhead.py --pairs 5 --steps 20480
    python benchmarks/overhead.py --pairs 5 --steps 20480 --ks 1 --chain-ks 1   # also divergence_estimator="chain"
    python benchmarks/overhead.py --device cuda   # on a machine with a GPU (benchmarks/gpu_cost.sh runs both)

Prints, per configuration, the median wall-time ratio PPODICE / PPO with its min and max, and the breakdown
(rollout, policy update without the discriminator, discriminator) in seconds per run.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any


def _timed(store: dict[str, float], key: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            store[key] = store.get(key, 0.0) + time.perf_counter() - start

    return wrapper


def worker(
    algo: str, n_disc_steps: int, steps: int, seed: int, env_id: str, device: str = "cpu", estimator: str = "joint"
) -> dict[str, float]:
    """Train once and return the timings (seconds)."""
    import torch as th

    th.set_num_threads(1)
    from stable_baselines3 import PPO

    from sb3_ppodice import PPODICE

    times: dict[str, float] = {}
    start = time.perf_counter()
    if algo == "ppo":
        model: Any = PPO("MlpPolicy", env_id, seed=seed, device=device)
    else:
        model = PPODICE(
            "MlpPolicy", env_id, seed=seed, device=device, n_disc_steps=n_disc_steps, divergence_estimator=estimator
        )
        trainer = model.disc_trainer
        trainer.train_steps = _timed(times, "discriminator", trainer.train_steps)
        trainer.estimate = _timed(times, "discriminator", trainer.estimate)
    model.collect_rollouts = _timed(times, "rollout", model.collect_rollouts)
    model.train = _timed(times, "train", model.train)
    model.learn(steps)
    times["total"] = time.perf_counter() - start
    times["policy_update"] = times["train"] - times.get("discriminator", 0.0)
    return times


def _run(algo: str, k: int, steps: int, seed: int, env_id: str, device: str, estimator: str = "joint") -> dict[str, float]:
    cmd = [sys.executable, __file__, "--worker", algo, "--k", str(k), "--steps", str(steps), "--seed", str(seed)]
    cmd += ["--env", env_id, "--device", device, "--estimator", estimator]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20480)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--ks", type=int, nargs="+", default=[1, 5])
    parser.add_argument("--chain-ks", type=int, nargs="*", default=[], help='K values of divergence_estimator="chain" too')
    parser.add_argument("--device", default="cpu", help="torch device of both algorithms (cpu, cuda)")
    parser.add_argument("--worker", choices=["ppo", "ppodice"], help=argparse.SUPPRESS)
    parser.add_argument("--k", type=int, default=5, help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--estimator", default="joint", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker, args.k, args.steps, args.seed, args.env, args.device, args.estimator)))
        return

    print(f"load average before: {os.getloadavg()}", flush=True)
    configs = [(f"K={k}", "joint", k) for k in args.ks] + [(f"chain K={k}", "chain", k) for k in args.chain_ks]
    runs: dict[str, list[dict[str, float]]] = {"ppo": [], **{name: [] for name, _, _ in configs}}
    for pair in range(args.pairs):
        runs["ppo"].append(_run("ppo", 0, args.steps, pair, args.env, args.device))
        for name, estimator, k in configs:
            runs[name].append(_run("ppodice", k, args.steps, pair, args.env, args.device, estimator))
        line = ", ".join(f"{name} {r[-1]['total']:.2f}s" for name, r in runs.items())
        print(f"pair {pair}: {line}", flush=True)
    print(f"load average after: {os.getloadavg()}")

    def _mean(rs: list[dict[str, float]], key: str) -> float:
        return statistics.mean(r.get(key, 0.0) for r in rs)

    ppo = runs["ppo"]
    print(f"\n{args.env}, {args.steps} steps, {args.pairs} pairs, one env, device {args.device}, one torch thread")
    print(f"PPO: total {_mean(ppo, 'total'):.2f}s, rollout {_mean(ppo, 'rollout'):.2f}s, update {_mean(ppo, 'train'):.2f}s")
    for name, _, _ in configs:
        rs = runs[name]
        ratios = [r["total"] / p["total"] for r, p in zip(rs, ppo)]
        print(
            f"PPODICE {name}: ratio median {statistics.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f}); "
            f"total {_mean(rs, 'total'):.2f}s = rollout {_mean(rs, 'rollout'):.2f}s + policy update "
            f"{_mean(rs, 'policy_update'):.2f}s + discriminator {_mean(rs, 'discriminator'):.2f}s (+ setup)"
        )


if __name__ == "__main__":
    main()
