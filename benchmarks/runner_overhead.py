"""
Sweep runner benchmark: overhead per run beyond the training itself, and 1- vs 2-worker throughput.

A sweep of ``--n-runs`` PPO CartPole-v1 runs (zoo settings, distinct seeds, about a minute each with the
default ``--n-timesteps``) runs twice through the local runner, with 1 worker and with 2, in fresh folders.

- overhead per run = (1-worker sweep wall time - sum of the runs' time inside ``model.learn()``) / n_runs:
  process start (a fork of the pre-warmed fork server, or with ``--launcher exec`` a fresh interpreter and its
  imports), env and model construction, writing the run folder, polling. The fork server's one-off start
  (once per sweep) is measured and printed separately;
- speed-up = 1-worker wall time / 2-worker wall time (ideal 2.0 on 2 idle cores; the target is >= 1.8).

Run it on an otherwise idle machine (both cores free) and paste the printed table into BENCHMARKS.md:

    python benchmarks/runner_overhead.py                       # 8 runs of about a minute: ~12 minutes
    python benchmarks/runner_overhead.py --n-runs 2 --n-timesteps 2048   # smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import time
from pathlib import Path

from sb3_ppodice.experiments import runner
from sb3_ppodice.experiments.plan import expand, parse_spec
from sb3_ppodice.experiments.runner import run_sweep


def _sweep(n_runs: int, n_timesteps: int) -> dict:
    return {
        "name": "bench_runner",
        "n_timesteps": n_timesteps,
        "envs": ["CartPole-v1"],
        "seeds": list(range(n_runs)),
        "evaluation": {"freq": max(1, n_timesteps // 4), "n_episodes": 5},
        "algorithms": {"ppo": {}},
    }


def _warm_forkserver() -> float:
    """Start the runner's fork server (once per sweep, not per run) and return how long that took."""
    start = time.perf_counter()
    process = runner._forkserver_context().Process(target=os.getpid)
    process.start()
    process.join()
    return time.perf_counter() - start


def _measure(runs: list, folder: Path, workers: int, launcher: str) -> dict:
    shutil.rmtree(folder, ignore_errors=True)
    start = time.perf_counter()
    outcome = run_sweep(runs, folder, workers=workers, progress=False, launcher=launcher)
    wall = time.perf_counter() - start
    if outcome.exit_code != 0:
        raise SystemExit(f"{len(outcome.failed)} runs failed in {folder}: see their result.json")
    learn = [json.loads((folder / run.run_id / "result.json").read_text())["learn_seconds"] for run in runs]
    return {"workers": workers, "wall_s": wall, "learn_s": learn}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-runs", type=int, default=8)
    parser.add_argument("--n-timesteps", type=int, default=150_000, help="per run (150k is about a minute here)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_runner"))
    parser.add_argument("--launcher", choices=("forkserver", "exec"), default=runner.default_launcher())
    args = parser.parse_args()

    runs = expand(parse_spec(_sweep(args.n_runs, args.n_timesteps)))
    startup = _warm_forkserver() if args.launcher == "forkserver" else 0.0
    one = _measure(runs, args.out / "workers_1", 1, args.launcher)
    two = _measure(runs, args.out / "workers_2", 2, args.launcher)
    overhead = (one["wall_s"] - sum(one["learn_s"])) / len(runs)
    speedup = one["wall_s"] / two["wall_s"]
    mean_learn = sum(one["learn_s"]) / len(runs)
    result = {
        "launcher": args.launcher,
        "forkserver_start_once_per_sweep_s": startup,
        "n_runs": len(runs),
        "n_timesteps": args.n_timesteps,
        "mean_learn_s_1_worker": mean_learn,
        "overhead_per_run_s": overhead,
        "wall_1_worker_s": one["wall_s"],
        "wall_2_workers_s": two["wall_s"],
        "speedup_2_vs_1": speedup,
        "cpu_count": os.cpu_count(),
        "load_average_at_end": os.getloadavg(),
        "machine": platform.platform(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "runner_overhead.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    print()
    header = "| launcher | runs | steps/run | learn() per run (s) | overhead per run (s) | 1 worker (s) | 2 workers (s) |"
    print(header + " speed-up |")
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.launcher} | {len(runs)} | {args.n_timesteps:,} | {mean_learn:.1f} | {overhead:.2f} | {one['wall_s']:.1f} | "
        f"{two['wall_s']:.1f} | {speedup:.2f}x |"
    )
    if args.launcher == "forkserver":
        print(f"(plus {startup:.1f} s once per sweep to start the pre-warmed fork server)")
    verdict = {True: "met", False: "NOT met"}
    print(f"\ntargets: overhead < 3 s ({verdict[overhead < 3]}), speed-up >= 1.8 ({verdict[speedup >= 1.8]})")


if __name__ == "__main__":
    main()
