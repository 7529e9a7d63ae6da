"""
Paired wall time of real sweep runs, PPODICE against PPO, with a profile of where each run's time goes.

Each run is a sweep's own run (its entry, evaluation protocol and diagnostics callback, trained by the harness's
``train_one``), shortened to ``--steps`` and run in its own subprocess. Pairs alternate which algorithm goes first;
the ratio is taken within a pair, on the run's whole wall time (env and model construction, training, evaluation,
diagnostics, writing the run folder). Run it with nothing else on the machine.

    python benchmarks/run_cost.py --env Hopper-v5 --steps 50000 --pairs 5
    python benchmarks/run_cost.py --env HalfCheetah-v5 --steps 50000 --pairs 5
    python benchmarks/run_cost.py --env Hopper-v5 --steps 1000000 --pairs 5 --out benchmarks/results/run_cost
    python benchmarks/run_cost.py --steps 1000000 --ppodice-algo ppodice_chain --out benchmarks/results/run_cost

Each finished run leaves its profile in ``--out`` (``<env>_<steps>/<algo>_<spec>_<seed>.json``), and a rerun of the same
command reads it instead of running again, so the 1M measurement (about 7 h on one core) can span several sittings:
an interrupted run starts again from scratch, and the pairs keep their alternation.

The defaults pair PPO of ``sweeps/mujoco_v5.yml`` with PPODICE of ``sweeps/mujoco_v5_02.yml`` (version 0.2's
defaults; ``--ppodice-algo ppodice_chain`` takes its chain-rule arm), the two halves of the published 1M comparison.
The profile (seconds per run, inclusive):

- ``rollout``: ``collect_rollouts`` without the evaluation and the diagnostics it calls back into;
- ``evaluation``: ``EvalCallback``'s evaluations;
- ``diagnostics``: ``PolicyDiagnosticsCallback``'s hooks (its CSV written at the training's end included);
- ``policy update``: ``train()`` without the discriminator;
- ``discriminator``: ``DiscriminatorTrainer.train_steps``, ``.estimate`` (the regulariser's, the whole-rollout
  ``train/divergence`` and the held-out one), ``.health`` and ``.recycle_``; building their input batches is in
  ``policy update``;
- ``other``: the rest of the run (construction, logging, writing files).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


_DEPTH: dict[str, int] = {}


def _timed(owner: Any, name: str, store: dict[str, float], key: str) -> None:
    """
    Wrap ``owner.name`` (a class attribute) so that its calls add their seconds to ``store[key]``; a call inside
    another call timed under the same key is not counted twice.
    """
    original: Callable[..., Any] = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        _DEPTH[key] = _DEPTH.get(key, 0) + 1
        start = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            _DEPTH[key] -= 1
            if _DEPTH[key] == 0:
                store[key] = store.get(key, 0.0) + time.perf_counter() - start

    setattr(owner, name, wrapper)


def one_run(spec: str, algo: str, env_id: str, seed: int, steps: int, folder: Path) -> dict[str, float]:
    """Train the sweep's run of ``algo`` on ``env_id`` with ``seed``, ``steps`` long, and return its profile."""
    import torch as th

    th.set_num_threads(1)
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    from sb3_ppodice import PPODICE
    from sb3_ppodice.common.callbacks import PolicyDiagnosticsCallback
    from sb3_ppodice.experiments.plan import expand, load_spec
    from sb3_ppodice.experiments.train import train_one
    from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer

    runs = [r for r in expand(load_spec(spec)) if r.algo == algo and r.env_id == env_id and r.seed == seed]
    if len(runs) != 1:
        raise SystemExit(f"{spec} has {len(runs)} runs of {algo} on {env_id} with seed {seed}; expected one")
    run = replace(runs[0], n_timesteps=steps, checkpoint_freq=0)
    times: dict[str, float] = {}
    _timed(OnPolicyAlgorithm, "collect_rollouts", times, "rollout_inclusive")
    _timed(EvalCallback, "_on_step", times, "evaluation")
    for hook in ("_on_step", "_on_rollout_start", "_on_rollout_end"):  # called inside collect_rollouts
        _timed(PolicyDiagnosticsCallback, hook, times, "diagnostics")
    for hook in ("_on_training_start", "_on_training_end"):
        _timed(PolicyDiagnosticsCallback, hook, times, "diagnostics_edges")
    _timed(PPO, "train", times, "train_inclusive")
    if PPODICE.train is not PPO.train:  # PPODICE has its own copy of train() (the DiceUpdate mixin)
        _timed(PPODICE, "train", times, "train_inclusive")
    for name in ("train_steps", "estimate", "health", "recycle_"):
        _timed(DiscriminatorTrainer, name, times, "discriminator")
    shutil.rmtree(folder, ignore_errors=True)
    start = time.perf_counter()
    train_one(run, folder)
    times["total"] = time.perf_counter() - start
    times["diagnostics"] = times.get("diagnostics", 0.0)  # what the two lines below subtract
    # the diagnostics' rollout-end hook runs inside collect_rollouts; the evaluation runs inside _on_step of it
    times["rollout"] = times["rollout_inclusive"] - times.get("evaluation", 0.0) - times.get("diagnostics", 0.0)
    times["policy_update"] = times["train_inclusive"] - times.get("discriminator", 0.0)
    times["other"] = times["total"] - times["rollout_inclusive"] - times["train_inclusive"] - times.get("diagnostics_edges", 0)
    times["diagnostics"] += times.pop("diagnostics_edges", 0.0)
    return times


def _child(args: argparse.Namespace, algo: str, spec: str, seed: int) -> dict[str, float]:
    """One run in its own process; a run whose profile is already in ``--out`` is read, not run again."""
    folder = args.out.resolve() / f"{args.env}_{args.steps}" / f"{algo}_{Path(spec).stem}_{seed}"
    profile = folder.with_suffix(".json")
    if profile.is_file():
        return json.loads(profile.read_text())
    spec_path = str(Path(spec).resolve())
    command = [sys.executable, __file__, "--one", algo, spec_path, args.env, str(seed), str(args.steps), str(folder)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=REPO)
    if done.returncode != 0:
        raise SystemExit(f"{algo} seed {seed} failed (exit {done.returncode}):\n{done.stderr[-4000:]}")
    times = json.loads(done.stdout.strip().splitlines()[-1])
    profile.write_text(json.dumps(times))  # the run folder itself is rewritten by a rerun; its profile is kept
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--ppo-spec", default=str(REPO / "sweeps" / "mujoco_v5.yml"))
    parser.add_argument("--ppodice-spec", default=str(REPO / "sweeps" / "mujoco_v5_02.yml"))
    parser.add_argument(
        "--ppodice-algo", default="ppodice", help="the PPODICE entry of --ppodice-spec (ppodice_chain: the chain-rule arm)"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/bench_run_cost"))
    parser.add_argument("--one", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        algo, spec, env_id, seed, steps, folder = args.one
        print(json.dumps(one_run(spec, algo, env_id, int(seed), int(steps), Path(folder))))
        return

    print(time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "load average before:", os.getloadavg())
    specs = {"ppo": args.ppo_spec, "ppodice": args.ppodice_spec}
    entries = {"ppo": "ppo", "ppodice": args.ppodice_algo}
    pairs: list[dict[str, dict[str, float]]] = []
    for pair in range(args.pairs):
        order = ["ppo", "ppodice"] if pair % 2 == 0 else ["ppodice", "ppo"]
        result = {algo: _child(args, entries[algo], specs[algo], pair) for algo in order}
        pairs.append(result)
        ratio = result["ppodice"]["total"] / result["ppo"]["total"]
        print(
            f"pair {pair} (seed {pair}, {order[0]} first): ppo {result['ppo']['total']:.1f} s, "
            f"ppodice {result['ppodice']['total']:.1f} s, ratio {ratio:.3f}",
            flush=True,
        )
    print("load average after:", os.getloadavg())
    ratios = [p["ppodice"]["total"] / p["ppo"]["total"] for p in pairs]
    print(
        f"\n{args.env}, {args.steps} steps per run, {args.pairs} pairs: PPODICE / PPO wall time, median "
        f"{statistics.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f})"
    )
    keys = ["total", "rollout", "evaluation", "diagnostics", "policy_update", "discriminator", "other"]
    print("| algorithm | " + " | ".join(keys) + " |")
    print("|---|" + "---|" * len(keys))
    for algo in ("ppo", "ppodice"):
        means = [statistics.mean(p[algo].get(key, 0.0) for p in pairs) for key in keys]
        print(f"| {algo} | " + " | ".join(f"{m:.1f}" for m in means) + " |")


if __name__ == "__main__":
    main()
