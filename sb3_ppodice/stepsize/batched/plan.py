"""The dry run of a batched spec: the time estimate per panel (from measured rates) and the shard plan."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sb3_ppodice.experiments.progress import duration
from sb3_ppodice.experiments.layout import (
    read_json,
)
from sb3_ppodice.stepsize.batched.checkpoint import (
    read_iteration,
)
from sb3_ppodice.stepsize.batched.spec import KIND, BatchedSpec, Panel
from sb3_ppodice.stepsize.batched.store import (
    PANEL_FILE,
    checkpoint_iteration,
    panel_done,
    panel_folder,
    shard_counts,
    shard_paths,
)

__all__ = ["STEPS_PER_SECOND", "plan_lines", "shard_iterations", "shard_plan", "todo_panels"]

#: Agent-steps per second of one panel on one core of the 2-core machine of BENCHMARKS.md (REINFORCE, 800 agents),
#: by approximator and policy: the basis of the dry run's time estimate
STEPS_PER_SECOND: dict[tuple[str, str, str], float] = {
    ("reinforce", "linear", "softmax"): 1.9e6,
    ("reinforce", "linear", "squashed_gaussian"): 2.1e6,
    ("reinforce", "mlp", "softmax"): 0.85e6,
    ("reinforce", "mlp", "squashed_gaussian"): 0.95e6,
    ("ppo", "linear", "softmax"): 4e4,
    ("ppo", "linear", "squashed_gaussian"): 4e4,
    ("ppo", "mlp", "softmax"): 4e4,
    ("ppo", "mlp", "squashed_gaussian"): 4e4,
    # PPODICE: PPO's rate over the paired time ratio of benchmarks/batched_dice_cost.py (2.39 for both; BENCHMARKS.md)
    ("ppodice", "linear", "softmax"): 1.7e4,
    ("ppodice", "mlp", "softmax"): 1.7e4,
}


_MAX_STEPS = 200


def todo_panels(spec: BatchedSpec, out_dir: Path) -> list[Panel]:
    """:return: The unfinished panels, cheapest first (by the measured rates), so that a sweep stopped early holds as
    many panels as it can"""
    return sorted(
        (panel for panel in spec.panels if not panel_done(out_dir, spec, panel)),
        key=lambda panel: -STEPS_PER_SECOND[(panel.algorithm, panel.approximator, panel.policy)],
    )


def shard_plan(spec: BatchedSpec, out_dir: Path, todo: list[Panel], workers: int) -> dict[str, int]:
    """
    :return: Into how many shards each unfinished panel is trained: a panel with shard files on disk keeps their
        count; while fewer panels are left than workers, the workers are dealt out over them (3 workers, 2 panels:
        2 and 1 shards); else 1
    """
    plan = {}
    for index, panel in enumerate(todo):
        counts = shard_counts(out_dir, panel)
        if counts:
            plan[panel.name] = counts[-1]
        elif len(todo) < workers:
            plan[panel.name] = workers // len(todo) + (1 if index < workers % len(todo) else 0)
        else:
            plan[panel.name] = 1
    return plan


def plan_lines(spec: BatchedSpec, out_dir: Path, workers: int) -> list[str]:
    """:return: The dry run's lines: panels, agents, what is finished, and the time at the cap (an upper bound)"""
    panels = spec.panels
    done = [panel for panel in panels if panel_done(out_dir, spec, panel)]
    cap_steps = spec.n * spec.max_iterations * spec.n_episodes * _MAX_STEPS
    lines = [
        f"Sweep {spec.name!r} (kind {KIND}): {len(panels)} panels x {spec.n} agents = {len(panels) * spec.n:,} agents",
        f"  {len(spec.algorithms)} algorithms x {len(spec.policies)} policies x {len(spec.approximators)} approximators"
        f" x {len(spec.optimizers)} optimizers; step sizes log-uniform in [{spec.low:g}, {spec.high:g}] (seed {spec.seed})",
        (
            f"  {spec.n_episodes} episodes per iteration, no early stop: every agent runs {spec.max_iterations} iterations"
            f" (final return: the mean of its last {spec.final_episodes} episodes; success: mean - 3 sd /"
            f" sqrt({spec.n_episodes}) >= {spec.threshold:g} first reached); baseline: {spec.baseline}"
            if spec.final_return
            else f"  {spec.n_episodes} episodes per iteration, stop at mean - 3 sd / sqrt({spec.n_episodes}) >="
            f" {spec.threshold:g} or {spec.max_iterations} iterations; baseline: {spec.baseline}"
        ),
        *(
            [f"  RMSprop: v <- v + {spec.rmsprop_beta:g} (g^2 - v), eps {spec.rmsprop_eps:g}"]
            if "rmsprop" in spec.optimizers
            else []
        ),
        *([f"  PPO entropy coefficient: {spec.ent_coef:g}"] if spec.ent_coef else []),
        f"  finished: {len(done)} of {len(panels)} panels",
        "  panel                                      time if every agent ran to the cap with 200-step episodes",
    ]
    total = 0.0
    measured: dict[tuple[str, str, str], list[float]] = {}
    for panel in done:
        info = read_json(panel_folder(out_dir, panel) / PANEL_FILE) or {}
        if "wall_s" in info and info.get("shards", 1) == 1:  # a split panel's wall time is not one worker's
            measured.setdefault((panel.algorithm, panel.approximator, panel.policy), []).append(float(info["wall_s"]))
    expected, n_expected = 0.0, 0
    for panel in panels:
        kind = (panel.algorithm, panel.approximator, panel.policy)
        seconds = cap_steps / STEPS_PER_SECOND[kind]
        if panel not in done:
            total += seconds
            if kind in measured:
                expected, n_expected = expected + float(np.median(measured[kind])), n_expected + 1
        note = "  (finished)" if panel in done else ""
        resumed = None if panel in done else checkpoint_iteration(out_dir, spec, panel)
        if resumed is not None:
            note = f"  (resumes at iteration {resumed + 1} of {spec.max_iterations}, from its checkpoint)"
        shards = None if panel in done else shard_iterations(out_dir, spec, panel)
        if shards is not None:
            at = ", ".join("finished" if i is None else "from the split point" if i < 0 else str(i + 1) for i in shards)
            note = f"  (resumes in {len(shards)} shards, at iterations {at} of {spec.max_iterations})"
        lines.append(f"  {panel.name:<42} {duration(seconds):>8}{note}")
    left = todo_panels(spec, out_dir)
    plan = shard_plan(spec, out_dir, left, workers)
    split = {name: k for name, k in plan.items() if k > 1}
    if split:
        listed = ", ".join(f"{name} in {k}" for name, k in split.items())
        lines.append(f"  split into shards that train side by side (same results): {listed}")
    parallel = max(1, min(workers, sum(plan.values())))
    lines.append(
        f"  left: at most {duration(total / parallel)} with {workers} worker(s)"
        " (an upper bound: agents that reach the threshold, collapse onto short episodes or freeze leave early)"
    )
    if n_expected:
        lines.append(
            f"  from the finished panels of the same algorithm, policy and approximator: about {duration(expected)} of"
            f" one worker's time for {n_expected} of the {len(left)} panels left (rough: the optimiser"
            " and step sizes change the work, and only SGD and RMSprop agents can be fast-forwarded)"
        )
    return lines


def shard_iterations(out_dir: Path, spec: BatchedSpec, panel: Panel) -> list[int | None] | None:
    """
    :return: For a panel with shard files on disk, each shard's checkpoint iteration (None: finished; -1: missing
        or unusable, rebuilt from the split point when the sweep runs); None if it has no shard files
    """
    counts = shard_counts(out_dir, panel)
    if not counts:
        return None
    n_shards, panel_hash = counts[-1], spec.panel_hash(panel)
    out: list[int | None] = []
    for shard in range(n_shards):
        checkpoint, finished = shard_paths(out_dir, panel, shard, n_shards)
        if finished.is_file():
            out.append(None)
            continue
        iteration = read_iteration(checkpoint, panel_hash)
        out.append(-1 if iteration is None else iteration)
    return out
