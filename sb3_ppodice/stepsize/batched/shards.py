"""
One panel on several cores: its agents split into ``k`` shards, each trained in its own process, and merged back.

Agents are independent bit for bit (an agent's numbers do not depend on which agents share its batch), so a panel
trained in shards ends with exactly the numbers of one trained whole. Shard ``i`` of ``k`` owns the agents whose
index ``a`` has ``a % k == i`` (interleaved, so that each shard gets step sizes from the whole range and about the
same work); it carries the whole per-agent table and curves, but only its own agents' columns change. The merge
takes each agent's columns from its shard.

A panel can be split at any iteration: before its first (:func:`~.engine.start_state`) or from a checkpoint. Each
shard then checkpoints and resumes like a panel (:mod:`~.checkpoint`), and a finished shard keeps its result in a
small file until the other shards are done (:func:`save_result`), so a sweep stopped with some shards finished
loses none of them.
"""

import copy
import json
from pathlib import Path

import numpy as np

from sb3_ppodice.stepsize.batched.checkpoint import FORMAT, UNREADABLE, PanelState, write_npz
from sb3_ppodice.stepsize.batched.engine import PanelResult

__all__ = ["ShardError", "load_result", "merge_results", "owned", "result_of", "save_result", "split_state"]


class ShardError(ValueError):
    """Shard results that do not make up one panel, or a shard file that cannot be used."""


def owned(n_agents: int, shard: int, n_shards: int) -> np.ndarray:
    """:return: The indices of the agents that shard ``shard`` of ``n_shards`` owns"""
    return np.arange(shard, n_agents, n_shards)


def split_state(state: PanelState, n_shards: int) -> list[PanelState]:
    """
    :param state: A panel's state with generator states (a checkpoint's or :func:`~.engine.start_state`'s); it is
        not changed
    :param n_shards: Into how many shards, >= 1
    :return: One state per shard: its own agents still training, their parameters, optimiser and generator states,
        a copy of the table and curves, and the step counters (shard 0 carries the panel's counts so far, the others
        start from 0, so that the merged counts are their sum; each shard carries the wall time so far)
    """
    if n_shards < 1:
        raise ValueError(f"n_shards={n_shards} must be >= 1")
    if len(state.generator_states) != len(state.ids):
        raise ValueError(f"{len(state.generator_states)} generator states for {len(state.ids)} agents: cannot split")
    shards = []
    for shard in range(n_shards):
        rows = (state.ids % n_shards == shard).nonzero().squeeze(1)
        optimizer = copy.deepcopy(state.optimizer)
        optimizer.keep(rows)
        dice = None
        if state.dice is not None:
            dice = copy.deepcopy(state.dice)
            dice.keep(rows)
        first = shard == 0
        shards.append(
            PanelState(
                iteration=state.iteration,
                ids=state.ids[rows].clone(),
                params={key: value[rows].clone() for key, value in state.params.items()},
                optimizer=optimizer,
                generator_states=[state.generator_states[i].clone() for i in rows.tolist()],
                agents={key: value.copy() for key, value in state.agents.items()},
                curves={key: value.copy() for key, value in state.curves.items()},
                agent_steps=state.agent_steps if first else 0,
                agent_steps_skipped=state.agent_steps_skipped if first else 0,
                wall_s=state.wall_s,
                resumed_at=state.resumed_at,
                dice=dice,
            )
        )
    return shards


def result_of(state: PanelState) -> PanelResult:
    """:return: The result of a state none of whose agents is still training (a shard whose agents all finished
    before the split)"""
    if len(state.ids):
        raise ValueError(f"{len(state.ids)} agents are still training: train them (train_panel) first")
    return PanelResult(
        state.agents, state.curves, state.wall_s, state.agent_steps, state.agent_steps_skipped, state.iteration,
        resumed_at=state.resumed_at,
    )  # fmt: skip


def merge_results(results: list[PanelResult]) -> PanelResult:
    """
    :param results: The finished shards' results, shard ``i`` at position ``i``
    :return: The panel's result: each agent's row and curves from the shard that owns it, the summed step counters,
        the last iteration any shard ran, every iteration any shard resumed at, and the longest shard's wall time
    """
    n_shards = len(results)
    if not n_shards:
        raise ShardError("no shard results to merge")
    n_agents = len(results[0].agents["seed"])
    for result in results:
        if not np.array_equal(result.agents["seed"], results[0].agents["seed"]) or set(result.agents) != set(
            results[0].agents
        ):
            raise ShardError("the shard results are not of one panel: their agents differ")
    agents = {key: value.copy() for key, value in results[0].agents.items()}
    curves = {key: value.copy() for key, value in results[0].curves.items()}
    for shard, result in enumerate(results):
        mine = owned(n_agents, shard, n_shards)
        for key, value in result.agents.items():
            agents[key][mine] = value[mine]
        for key, value in result.curves.items():
            curves[key][:, mine] = value[:, mine]
    return PanelResult(
        agents,
        curves,
        max(result.wall_s for result in results),
        sum(result.agent_steps for result in results),
        sum(result.agent_steps_skipped for result in results),
        max(result.iterations_run for result in results),
        resumed_at=tuple(sorted({i for result in results for i in result.resumed_at})),
        shards=n_shards,
    )


def save_result(path: str | Path, result: PanelResult, panel_hash: str) -> Path:
    """Write a finished shard's result (tables, curves, counters) atomically; :return: the file"""
    meta = {
        "format": FORMAT,
        "hash": panel_hash,
        "kind": "shard result",
        "wall_s": result.wall_s,
        "agent_steps": result.agent_steps,
        "agent_steps_skipped": result.agent_steps_skipped,
        "iterations_run": result.iterations_run,
        "resumed_at": list(result.resumed_at),
        "agents": list(result.agents),
        "curves": list(result.curves),
    }
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
    arrays.update({f"agents.{key}": value for key, value in result.agents.items()})
    arrays.update({f"curves.{key}": value for key, value in result.curves.items()})
    return write_npz(path, arrays)


def load_result(path: str | Path, panel_hash: str) -> PanelResult:
    """:raises ShardError: If the file is not a shard result of this panel or cannot be read"""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if not isinstance(meta, dict) or meta.get("kind") != "shard result" or meta.get("format") != FORMAT:
                raise ShardError(f"{path} is not a shard result of this version")
            if meta.get("hash") != panel_hash:
                raise ShardError(f"{path} was written for other settings (hash {meta.get('hash')}, this panel {panel_hash})")
            return PanelResult(
                agents={key: np.array(data[f"agents.{key}"]) for key in meta["agents"]},
                curves={key: np.array(data[f"curves.{key}"]) for key in meta["curves"]},
                wall_s=float(meta["wall_s"]),
                agent_steps=int(meta["agent_steps"]),
                agent_steps_skipped=int(meta["agent_steps_skipped"]),
                iterations_run=int(meta["iterations_run"]),
                resumed_at=tuple(int(i) for i in meta["resumed_at"]),
            )
    except ShardError:
        raise
    except UNREADABLE as error:
        raise ShardError(f"cannot read the shard result {path}: {error!r}") from error
