"""
The folder of a ``stepsize_batched`` sweep: one folder per finished panel, written whole or not at all.

::

    <out>/plan.json                     the spec (parsed) and the command, {"sweep": {"kind": "stepsize_batched", ...}}
    <out>/sweep.yml                     the spec file as given
    <out>/panels/<panel>/panel.json     hash of the panel's settings, wall time, agent-steps, versions
    <out>/panels/<panel>/agents.parquet one row per agent: step size, seed, success, iterations, final return / entropy
    <out>/panels/<panel>/curves.parquet return, entropy and far-goal fraction per agent at log-spaced iterations
    <out>/checkpoints/<panel>.npz       a running panel's last checkpoint (deleted once the panel is written)
    <out>/checkpoints/<panel>.shard-<i>-of-<k>.npz       the same for one shard of a panel split across workers
    <out>/checkpoints/<panel>.shard-<i>-of-<k>.done.npz  a finished shard's result, until every shard is done

A panel is written into a hidden temporary folder and renamed into place when complete, so an interrupted sweep
leaves no half panel behind; a panel whose ``panel.json`` hash differs from the spec's is computed again.
"""

import os
import re
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_ppodice.experiments.layout import atomic_write_json, read_json
from sb3_ppodice.experiments.train import package_versions
from sb3_ppodice.stepsize.batched.checkpoint import read_iteration
from sb3_ppodice.stepsize.batched.engine import PanelResult
from sb3_ppodice.stepsize.batched.spec import BatchedSpec, Panel

__all__ = [
    "CHECKPOINTS_DIR",
    "PANELS_DIR",
    "PANEL_FILE",
    "checkpoint_iteration",
    "checkpoint_path",
    "curve_iterations",
    "load_panels",
    "panel_done",
    "panel_folder",
    "shard_counts",
    "shard_paths",
    "write_panel",
]

PANELS_DIR = "panels"
CHECKPOINTS_DIR = "checkpoints"
AGENTS_FILE = "agents.parquet"
CURVES_FILE = "curves.parquet"
PANEL_FILE = "panel.json"
#: Log-spaced iterations kept in ``curves.parquet`` (about this many between 1 and the cap)
CURVE_POINTS = 120


def panel_folder(out_dir: Path, panel: Panel) -> Path:
    return out_dir / PANELS_DIR / panel.name


def checkpoint_path(out_dir: Path, panel: Panel) -> Path:
    """:return: Where a running panel keeps its checkpoint"""
    return out_dir / CHECKPOINTS_DIR / f"{panel.name}.npz"


def shard_paths(out_dir: Path, panel: Panel, shard: int, n_shards: int) -> tuple[Path, Path]:
    """:return: Where shard ``shard`` (from 0) of ``n_shards`` keeps its checkpoint, and its result once finished"""
    stem = out_dir / CHECKPOINTS_DIR / f"{panel.name}.shard-{shard + 1}-of-{n_shards}"
    return stem.with_name(f"{stem.name}.npz"), stem.with_name(f"{stem.name}.done.npz")


def shard_counts(out_dir: Path, panel: Panel) -> list[int]:
    """:return: The shard counts of the panel's shard files on disk (normally none or one), in increasing order"""
    found = set()
    for path in (out_dir / CHECKPOINTS_DIR).glob(f"{panel.name}.shard-*-of-*.npz"):
        match = re.fullmatch(rf"{re.escape(panel.name)}\.shard-(\d+)-of-(\d+)(\.done)?\.npz", path.name)
        if match:
            found.add(int(match.group(2)))
    return sorted(found)


def checkpoint_iteration(out_dir: Path, spec: BatchedSpec, panel: Panel) -> int | None:
    """:return: The iteration of the panel's checkpoint for the spec's current settings, or None"""
    return read_iteration(checkpoint_path(out_dir, panel), spec.panel_hash(panel))


def panel_done(out_dir: Path, spec: BatchedSpec, panel: Panel) -> bool:
    """:return: Whether the panel's folder holds a finished result for the spec's current settings"""
    info = read_json(panel_folder(out_dir, panel) / PANEL_FILE)
    return info is not None and info.get("hash") == spec.panel_hash(panel)


def curve_iterations(max_iterations: int, points: int = CURVE_POINTS) -> np.ndarray:
    """:return: About ``points`` distinct iterations from 1 to ``max_iterations``, log-spaced, both ends included"""
    return np.unique(np.round(np.geomspace(1, max_iterations, points)).astype(np.int64))


def write_panel(out_dir: Path, spec: BatchedSpec, panel: Panel, result: PanelResult) -> Path:
    """Write a finished panel atomically; :return: its folder"""
    final = panel_folder(out_dir, panel)
    tmp = final.with_name(f".{panel.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    agents = pd.DataFrame({"agent": np.arange(len(result.agents["seed"])), **result.agents})
    agents.to_parquet(tmp / AGENTS_FILE, index=False)
    keep = curve_iterations(spec.max_iterations)
    n_agents = len(agents)
    curves = pd.DataFrame(
        {
            "agent": np.tile(np.arange(n_agents, dtype=np.int32), len(keep)),
            "iteration": np.repeat(keep.astype(np.int32), n_agents),
            **{name: values[keep - 1].reshape(-1) for name, values in result.curves.items()},
        }
    )
    curves = curves.dropna(subset=["return"]).sort_values(["agent", "iteration"], ignore_index=True)
    curves.to_parquet(tmp / CURVES_FILE, index=False, compression="zstd")
    info: dict[str, Any] = {
        "hash": spec.panel_hash(panel),
        "panel": panel.name,
        "wall_s": round(result.wall_s, 1),
        "agent_steps": result.agent_steps,
        "agent_steps_fast_forwarded": result.agent_steps_skipped,
        "iterations_run": result.iterations_run,
        **({"resumed_at": list(result.resumed_at)} if result.resumed_at else {}),
        **({"shards": result.shards} if result.shards > 1 else {}),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "versions": package_versions(),
    }
    atomic_write_json(tmp / PANEL_FILE, info)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


def load_panels(out_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """
    :return: ``(agents, curves, panels)`` of every finished panel under ``out_dir``, with a ``panel`` column and the
        panel's ``algorithm, policy, approximator, optimizer`` split out
    """
    agents, curves, infos = [], [], []
    root = Path(out_dir) / PANELS_DIR
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        info = read_json(folder / PANEL_FILE)
        if folder.name.startswith(".") or info is None:
            continue
        algorithm, policy, approximator, optimizer = folder.name.split("-")
        labels = {"panel": folder.name, "algorithm": algorithm, "policy": policy, "approximator": approximator}
        labels["optimizer"] = optimizer
        agents.append(pd.read_parquet(folder / AGENTS_FILE).assign(**labels))
        curves.append(pd.read_parquet(folder / CURVES_FILE).assign(panel=folder.name))
        infos.append({**labels, **{k: info[k] for k in ("wall_s", "agent_steps", "agent_steps_fast_forwarded")}})
    if not agents:
        return pd.DataFrame(), pd.DataFrame(), pd.DataFrame()
    return pd.concat(agents, ignore_index=True), pd.concat(curves, ignore_index=True), pd.DataFrame(infos)
