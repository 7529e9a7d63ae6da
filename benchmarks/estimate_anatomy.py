"""
What the joint divergence estimate is made of on a run's own states: which transitions carry its log-mean-exp, and
where the discriminator's output on rare states has gone (docs/defaults.md, "Calibration: the estimate on rare
states").

Two commands, on finished run folders of the harness (they need ``model.zip`` and ``vecnormalize.pkl``)::

    python benchmarks/estimate_anatomy.py survey RUN_FOLDER... --out benchmarks/results/estimate_anatomy/survey.csv
    python benchmarks/estimate_anatomy.py testbed RUN_FOLDER --updates 60 --seed 0 [--set key=value ...] \\
        --out benchmarks/results/estimate_anatomy/testbed.csv

* ``survey``: the run's final policy collects one fresh rollout (its ``VecNormalize`` statistics frozen), and the
  run's final discriminator reads it, as the health check does before an update (``theta = theta_old``, so the
  true divergence is 0). It reports the estimate, its effective sample size (``effective_share``), the share of the
  log-mean-exp carried by the termination rows (whose ``s'`` is the reset state) and the discriminator's output at
  the reset states against its median on the rollout.
* ``testbed``: the run's final policy held fixed between rollouts (restored before each one), a *fresh*
  discriminator (the run's settings, with ``--set`` overrides), trained as ``PPODICE`` trains it, with the policy's
  learning rate held at ``--lr`` (the discriminator's follows it). The same numbers per update, from the health
  check. A drift of the output at the reset states shows up within minutes, so remedies can be screened here
  before a 1M-step run.

Joint estimator only (``divergence_estimator="joint"``); single-env runs (the MuJoCo recipes).
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import pickle
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ppodice import PPODICE
from sb3_ppodice.experiments import integration
from sb3_ppodice.ppodice.discriminator import DiscBatch
from sb3_ppodice.ppodice.divergences import effective_share, logmeanexp


class _Hold(BaseCallback):
    """
    Restore the policy's weights before every rollout (``state`` None: do nothing), and keep what the update before
    it logged: the estimate after the update and PPO's ``approx_kl``.
    """

    def __init__(self, state: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.state = state
        self.after: list[tuple[float, float]] = []

    def _on_rollout_start(self) -> None:
        logged = self.model.logger.name_to_value
        if "train/divergence" in logged:
            self.after.append((float(logged["train/divergence"]), float(logged["train/approx_kl"])))
        if self.state is not None:
            self.model.policy.load_state_dict(self.state)

    def _on_step(self) -> bool:
        return True


def build(run: Path, overrides: dict[str, Any], seed: int, learning_rate: float | None = None) -> PPODICE:
    """
    A model with the run's settings (and ``overrides``) on its env, whose ``VecNormalize`` statistics are the run's
    final ones, frozen. Its networks are fresh.
    """
    config = yaml.safe_load((run / "config.yml").read_text())
    hyperparams = {**config["hyperparams"], **overrides}
    if hyperparams.get("divergence_estimator", "joint") != "joint":
        raise SystemExit(f"{run}: divergence_estimator {hyperparams['divergence_estimator']!r}; only 'joint' is read here")
    if learning_rate is not None:
        hyperparams["learning_rate"] = learning_rate
    algo_class = json.loads((run / "run.json").read_text())["algo_class"]
    model, env, _, _ = integration.build_training(algo_class, config["env_id"], hyperparams, seed, None)
    if env.num_envs != 1:
        raise SystemExit(f"{run}: {env.num_envs} envs; only single-env runs are read here")
    with open(run / "vecnormalize.pkl", "rb") as f:
        saved = pickle.load(f)
    env.obs_rms, env.ret_rms, env.training = copy.deepcopy(saved.obs_rms), copy.deepcopy(saved.ret_rms), False
    return model


def anatomy(model: PPODICE, batch: DiscBatch, episode_starts: np.ndarray, truncated: set[int]) -> dict[str, float]:
    """
    The estimate on ``batch`` (one env's rollout, in time order) taken apart.

    :param episode_starts: The rollout's episode-start flags, shape ``(n,)``, read before the buffer was flattened
    :param truncated: Rows that ended an episode at a time limit (their ``s'`` is the true next state)
    """
    with th.no_grad():
        g = model.disc_trainer.outputs(batch.obs, batch.rep)
    n0, n, gamma = batch.n0, batch.n, model.gamma
    g0, g_s, g_next = g[:n0], g[n0 : n0 + n], g[n0 + n :]
    residual = g_s - gamma * g_next
    weights = th.softmax(residual, dim=0)
    # a termination row: the next row starts an episode and the time limit did not end it, so s' is the reset state
    ends = [t for t in range(n - 1) if episode_starts[t + 1] > 0.5 and t not in truncated]
    median = float(g_s.median())
    keep = th.ones(n, dtype=th.bool)
    keep[ends] = False
    return {
        "estimate": float((1.0 - gamma) * g0.mean() - logmeanexp(residual)),
        "estimate_without_terminations": float((1.0 - gamma) * g0.mean() - logmeanexp(residual[keep])),
        "ess": effective_share(weights),
        "largest_weight": float(weights.max()),
        "terminations": float(len(ends)),
        "termination_weight": float(weights[ends].sum()) if ends else 0.0,
        "g_reset_minus_median": float(g_next[ends].mean()) - median if ends else float("nan"),
        "g_min_minus_median": float(g.min()) - median,
        "g_max_minus_median": float(g.max()) - median,
    }


def _rollout_facts(model: PPODICE) -> tuple[np.ndarray, set[int]]:
    buf = model.rollout_buffer
    return buf.episode_starts.copy().reshape(-1), {t for (t, _env) in buf._truncations}


def survey(run: Path, seed: int) -> dict[str, Any]:
    """The run's final policy and discriminator on one fresh rollout."""
    model = build(run, {}, seed)
    env = model.get_env()
    assert env is not None
    model = PPODICE.load(run / "model.zip", env=env, device="cpu")
    model._setup_learn(model.n_steps, None)
    callback = _Hold()
    callback.init_callback(model)
    model.collect_rollouts(env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    starts, truncated = _rollout_facts(model)
    model.rollout_buffer.prepare()
    return {"run": str(run), **anatomy(model, model._rollout_batch(), starts, truncated)}


def testbed(run: Path, updates: int, seed: int, overrides: dict[str, Any], learning_rate: float) -> list[dict[str, Any]]:
    """A fresh discriminator trained on rollouts of the run's final policy, held fixed; one row per update."""
    model = build(run, overrides, seed, learning_rate)
    final = PPODICE.load(run / "model.zip", device="cpu")
    state = copy.deepcopy(final.policy.state_dict())
    model.policy.load_state_dict(state)
    rows: list[dict[str, Any]] = []
    health = model.disc_trainer.health

    def spy(batch: DiscBatch) -> Any:
        starts, truncated = _rollout_facts(model)
        rows.append({"update": len(rows), **anatomy(model, batch, starts, truncated)})
        return health(batch)

    model.disc_trainer.health = spy  # type: ignore[method-assign]
    hold = _Hold(state)
    model.learn(updates * model.n_steps, callback=hold)
    # update k's health check reads the rollout after update k - 1: its estimate after the update sits beside it
    after = [(float("nan"), float("nan")), *hold.after]
    for row, (estimate, approx_kl) in zip(rows, after + [(float("nan"), float("nan"))] * (len(rows) - len(after))):
        row["estimate_after_previous_update"], row["approx_kl_previous_update"] = estimate, approx_kl
    return rows


def _parse_overrides(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set {pair!r}: expected key=value")
        out[key] = yaml.safe_load(value)
    return out


def _write(rows: list[dict[str, Any]], out: Path | None, append: bool) -> None:
    if not rows:
        return
    if out is None:
        writer = csv.DictWriter(sys.stdout, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    new = not (append and out.exists())
    with open(out, "w" if new else "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        if new:
            writer.writeheader()
        writer.writerows(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    one = sub.add_parser("survey", help="final policy and discriminator of each run, on one fresh rollout")
    one.add_argument("runs", nargs="+", type=Path)
    bed = sub.add_parser("testbed", help="a fresh discriminator on rollouts of a run's final policy, held fixed")
    bed.add_argument("run", type=Path)
    bed.add_argument("--updates", type=int, default=60)
    bed.add_argument("--lr", type=float, default=4e-4, help="the policy's learning rate, held constant (default 4e-4)")
    bed.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="overrides of the run's hyperparameters")
    for p in (one, bed):
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--out", type=Path, default=None, help="CSV to append to (default: print)")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    if args.command == "survey":
        _write([survey(run, args.seed) for run in args.runs], args.out, append=True)
        return 0
    overrides = _parse_overrides(args.set)
    rows = testbed(args.run, args.updates, args.seed, overrides, args.lr)
    label = " ".join(args.set) or "the run's settings"
    tagged = [{"run": str(args.run), "config": label, "seed": args.seed, **row} for row in rows]
    _write(tagged, args.out, append=True)
    late = [row for row in rows if row["update"] >= 5] or rows
    estimates = np.array([row["estimate"] for row in late])
    after = np.array([row.get("estimate_after_previous_update", np.nan) for row in late])
    print(
        f"{label}, seed {args.seed}: held-out estimate median {np.median(estimates):.4g}, min {estimates.min():.4g}; "
        f"ESS min {min(row['ess'] for row in late):.3g}; output at the reset states minus the median, last 20 updates: "
        f"median {np.nanmedian([row['g_reset_minus_median'] for row in rows[-20:]]):.3g}; estimate after an update: "
        f"median {np.nanmedian(after):.4g}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
