"""
Wall-time overhead of :class:`~sb3_ppodice.common.PolicyDiagnosticsCallback` at its default frequency.

Protocol: PPO (SB3 defaults: 2048 steps x 1 env, 10 epochs, minibatch 64) on Hopper-v5, one torch
thread, the same seed for every run. Runs alternate in pairs, without and with the callback, the
order swapped every other pair so that drift in machine load hits both arms alike. Per pair the
ratio ``t_with / t_without`` of ``model.learn`` wall time (model construction excluded); reported:
median ratio with min and max over the pairs. The time spent inside the callback's hooks is also
measured directly (a figure that does not depend on the machine's noise), as a fraction of the
learn time of the runs with the callback.

Acceptance: median overhead under 5 %.

Usage::

    python benchmarks/diagnostics_cost.py --pairs 5 --steps 20480
    python benchmarks/diagnostics_cost.py --quick            # 1 pair, 4096 steps: a smoke test
    python benchmarks/diagnostics_cost.py --record BENCHMARKS.md   # also append the result as Markdown
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import json
import platform
import statistics
import sys
import time
from typing import Any

import gymnasium as gym
import stable_baselines3
import torch as th
from stable_baselines3 import PPO

from sb3_ppodice.common import PolicyDiagnosticsCallback


class TimedDiagnostics(PolicyDiagnosticsCallback):
    """The callback with a stopwatch around the hooks that do its work."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.seconds = 0.0

    def _timed(self, hook: Any) -> None:
        start = time.perf_counter()
        hook()
        self.seconds += time.perf_counter() - start

    def _on_rollout_end(self) -> None:
        self._timed(super()._on_rollout_end)

    def _on_rollout_start(self) -> None:
        self._timed(super()._on_rollout_start)

    def _on_training_end(self) -> None:
        self._timed(super()._on_training_end)


def run_once(env_id: str, steps: int, seed: int, with_callback: bool) -> tuple[float, float]:
    """
    :param env_id: Gymnasium id
    :param steps: Training timesteps
    :param seed: Seed of the model and env
    :param with_callback: Train with the diagnostics callback
    :return: (learn wall time, seconds inside the callback's hooks)
    """
    model = PPO("MlpPolicy", env_id, seed=seed, device="cpu", verbose=0)
    callback = TimedDiagnostics() if with_callback else None
    start = time.perf_counter()
    model.learn(total_timesteps=steps, callback=callback)
    elapsed = time.perf_counter() - start
    model.env.close()  # type: ignore[union-attr]
    return elapsed, (callback.seconds if callback is not None else 0.0)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--pairs", type=int, default=5, help="Number of (without, with) pairs, >= 1 (5 for the record)")
    parser.add_argument("--steps", type=int, default=20480, help="Training timesteps per run")
    parser.add_argument("--env", default="Hopper-v5", help="Gymnasium environment id")
    parser.add_argument("--seed", type=int, default=0, help="Seed of every run")
    parser.add_argument("--quick", action="store_true", help="Smoke test: 1 pair of 4096 steps")
    parser.add_argument("--json", default=None, help="Write the raw timings to this JSON file")
    parser.add_argument("--record", default=None, help="Append the result as a Markdown section to this file")
    args = parser.parse_args(argv)
    if args.quick:
        args.pairs, args.steps = 1, 4096
    if args.pairs < 1 or args.steps < 1:
        parser.error("--pairs and --steps must be >= 1")

    th.set_num_threads(1)
    gym.make(args.env).close()  # fail early on a missing env
    # Warm-up (imports, allocator, MuJoCo): not measured
    run_once(args.env, 2048, args.seed, with_callback=True)

    without, with_cb, hook_seconds, ratios = [], [], [], []
    for pair in range(args.pairs):
        order = (False, True) if pair % 2 == 0 else (True, False)
        times: dict[bool, float] = {}
        for flag in order:
            times[flag], seconds = run_once(args.env, args.steps, args.seed, with_callback=flag)
            if flag:
                hook_seconds.append(seconds)
        without.append(times[False])
        with_cb.append(times[True])
        ratios.append(times[True] / times[False])
        print(
            f"pair {pair + 1}/{args.pairs}: without {times[False]:.2f} s, with {times[True]:.2f} s, "
            f"ratio {ratios[-1]:.4f}, in callback {hook_seconds[-1]:.3f} s",
            flush=True,
        )

    result = {
        "env": args.env,
        "steps": args.steps,
        "pairs": args.pairs,
        "seed": args.seed,
        "without_s": without,
        "with_s": with_cb,
        "ratios": ratios,
        "median_ratio": statistics.median(ratios),
        "min_ratio": min(ratios),
        "max_ratio": max(ratios),
        "callback_fraction": [s / t for s, t in zip(hook_seconds, with_cb, strict=True)],
        "torch_threads": th.get_num_threads(),
        "versions": {
            "python": platform.python_version(),
            "torch": th.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gym.__version__,
        },
        "machine": f"{platform.machine()}, {os.cpu_count()} logical CPUs",
    }
    overhead = 100.0 * (result["median_ratio"] - 1.0)
    inside = 100.0 * statistics.median(result["callback_fraction"])
    summary = (
        f"PPO {args.env}, {args.steps} steps, {args.pairs} pairs: median ratio {result['median_ratio']:.4f} "
        f"(min {result['min_ratio']:.4f}, max {result['max_ratio']:.4f}), overhead {overhead:+.2f} %; "
        f"time inside the callback {inside:.2f} % of learn time"
    )
    print(summary)
    if args.json:
        with open(args.json, "w") as file:
            json.dump(result, file, indent=2)
    if args.record:
        with open(args.record, "a") as file:
            file.write(
                "\n## Diagnostics callback overhead (`benchmarks/diagnostics_cost.py`)\n\n"
                f"Command: `python benchmarks/diagnostics_cost.py {' '.join(argv if argv is not None else sys.argv[1:])}`; "
                f"{result['machine']}, torch threads {result['torch_threads']}, versions {result['versions']}.\n\n"
                "| pair | without (s) | with (s) | ratio |\n|---:|---:|---:|---:|\n"
                + "".join(
                    f"| {i + 1} | {a:.2f} | {b:.2f} | {r:.4f} |\n"
                    for i, (a, b, r) in enumerate(zip(without, with_cb, ratios, strict=True))
                )
                + f"\n{summary}. Target: under 5 %.\n"
            )
    return result


if __name__ == "__main__":
    main()
