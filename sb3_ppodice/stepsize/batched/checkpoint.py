"""
A panel's state between two iterations, and its file: a panel stopped halfway resumes where its last checkpoint was
taken and ends with the same numbers, bit for bit, as a panel that ran through.

The state is everything :func:`~sb3_ppodice.stepsize.batched.engine.train_panel` carries from one
iteration to the next: the iteration, which agents are still training, their parameters, optimiser state and
generator states, the per-agent table and curves so far, and the counters. The file is one compressed ``.npz`` of
plain arrays (loaded with ``allow_pickle=False``: no code runs on load), tied to the panel's settings by their hash.
"""

import json
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

from sb3_ppodice.stepsize.batched.optim import RMSPROP_EPS, TORCH_RMSPROP_BETA, BatchedOptimizer
from sb3_ppodice.stepsize.batched.policies import Params

if TYPE_CHECKING:
    from sb3_ppodice.stepsize.batched.dice import DiceState

__all__ = ["FORMAT", "UNREADABLE", "CheckpointError", "PanelState", "load_state", "read_iteration", "save_state", "write_npz"]

#: Version of the file layout
FORMAT = 1


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used for this panel (other settings, other layout, unreadable)."""


@dataclass
class PanelState:
    """
    :param iteration: Iterations completed (the next one is ``iteration + 1``)
    :param ids: Panel index of each agent still training, ``(n,)`` int64
    :param params: Their parameters, ``(n, ...)``
    :param optimizer: Their optimiser (step sizes and state of the same ``n`` agents)
    :param generator_states: Their generators' states, in ``ids`` order (empty only before the first iteration,
        whose generators the engine creates itself)
    :param agents: The per-agent table so far (every agent of the panel)
    :param curves: The per-iteration curves so far, ``(max_iterations, N)`` each
    :param agent_steps: Environment steps taken so far
    :param agent_steps_skipped: Steps of fast-forwarded iterations so far
    :param wall_s: Wall time spent so far (over every segment)
    :param resumed_at: The iterations after which earlier segments resumed, in order
    :param dice: PPODICE's discriminators, their optimiser, lambdas and generators (PPODICE panels only)
    """

    iteration: int
    ids: th.Tensor
    params: Params
    optimizer: BatchedOptimizer
    generator_states: list[th.Tensor]
    agents: dict[str, np.ndarray]
    curves: dict[str, np.ndarray]
    agent_steps: int
    agent_steps_skipped: int
    wall_s: float
    resumed_at: tuple[int, ...] = ()
    dice: "DiceState | None" = None

    def generators(self) -> list[th.Generator]:
        """:return: New generators in the saved states"""
        out = []
        for state in self.generator_states:
            generator = th.Generator()
            generator.set_state(state)
            out.append(generator)
        return out


def _arrays(state: PanelState, panel_hash: str) -> dict[str, np.ndarray]:
    optimizer = state.optimizer
    meta = {
        "format": FORMAT,
        "hash": panel_hash,
        "iteration": state.iteration,
        "agent_steps": state.agent_steps,
        "agent_steps_skipped": state.agent_steps_skipped,
        "wall_s": state.wall_s,
        "resumed_at": list(state.resumed_at),
        "optimizer": optimizer.name,
        "optimizer_steps": optimizer.steps,
        "rmsprop_beta": optimizer.rmsprop_beta,
        "rmsprop_eps": optimizer.rmsprop_eps,
        # in their order: the gradient norm sums the parameters in it, so another order rounds differently
        "params": list(state.params),
        "buffers": list(optimizer.state),
        "agents": list(state.agents),
        "curves": list(state.curves),
    }
    if state.dice is not None:
        meta["dice_params"], meta["dice_buffers"] = list(state.dice.disc), list(state.dice.optimizer.state)
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta)), "ids": state.ids.numpy()}
    arrays.update(_optimizer_arrays("", state.params, optimizer))
    states = [generator.numpy() for generator in state.generator_states]
    arrays["generators"] = np.stack(states) if states else np.zeros((0, 0), dtype=np.uint8)
    arrays.update({f"agents.{key}": value for key, value in state.agents.items()})
    arrays.update({f"curves.{key}": value for key, value in state.curves.items()})
    if state.dice is not None:
        dice = state.dice
        arrays.update(_optimizer_arrays("dice.", dice.disc, dice.optimizer))
        arrays["dice.lam"] = dice.lam.numpy()
        arrays["dice.generators"] = np.stack([g.get_state().numpy() for g in dice.generators])
    return arrays


def _optimizer_arrays(prefix: str, params: Params, optimizer: BatchedOptimizer) -> dict[str, np.ndarray]:
    """Parameters and optimiser state under ``prefix`` (the policies': none; the discriminators': ``dice.``)"""
    arrays = {f"{prefix}param.{key}": value.detach().numpy() for key, value in params.items()}
    arrays[f"{prefix}opt.step_sizes"] = optimizer.step_sizes.numpy()
    if optimizer.agent_steps is not None:
        arrays[f"{prefix}opt.agent_steps"] = optimizer.agent_steps.numpy()
    for name, buffers in optimizer.state.items():
        arrays.update({f"{prefix}opt.{name}.{key}": value.numpy() for key, value in buffers.items()})
    return arrays


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """
    Write ``arrays`` as one compressed ``.npz`` to a temporary file, flush it to disk, and rename it into place: a
    stop while writing keeps the previous file whole.

    :return: The file
    :raises OSError: If it cannot be written (the temporary file is removed)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def save_state(path: str | Path, state: PanelState, panel_hash: str) -> Path:
    """
    Write the state atomically (:func:`write_npz`): a stop while writing keeps the last checkpoint whole.

    :param panel_hash: :meth:`~sb3_ppodice.stepsize.batched.spec.BatchedSpec.panel_hash` of the panel
    :return: The file
    :raises OSError: If it cannot be written (the temporary file is removed)
    """
    return write_npz(path, _arrays(state, panel_hash))


#: What reading a damaged or foreign file can raise (a truncated zip, a missing member, a corrupt stream)
UNREADABLE = (OSError, ValueError, EOFError, KeyError, TypeError, zipfile.BadZipFile, zlib.error)


def _meta(data: Any, path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(str(data["meta"]))
    except UNREADABLE as error:
        raise CheckpointError(f"{path} is not a panel checkpoint ({error})") from error
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise CheckpointError(f"{path} has checkpoint format {found!r}; this version reads {FORMAT}")
    return meta


def read_iteration(path: str | Path, panel_hash: str) -> int | None:
    """:return: The iteration a checkpoint was taken at, or None if there is none usable for ``panel_hash``"""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = _meta(data, path)
        return int(meta["iteration"]) if meta["hash"] == panel_hash else None
    except (CheckpointError, *UNREADABLE):
        return None


def _tensor(array: np.ndarray) -> th.Tensor:
    return th.from_numpy(np.array(array, copy=True))


def load_state(path: str | Path, panel_hash: str) -> PanelState:
    """
    :raises CheckpointError: If the file cannot be read, is not a checkpoint of this layout, or was taken for other
        settings
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = _meta(data, path)
            if meta.get("hash") != panel_hash:
                raise CheckpointError(
                    f"{path} was taken for other settings (hash {meta.get('hash')}, this panel {panel_hash})"
                )
            return _state(data, meta)
    except CheckpointError:
        raise
    except UNREADABLE as error:
        raise CheckpointError(f"cannot read the checkpoint {path}: {error!r}") from error


def _state(data: Any, meta: dict[str, Any]) -> PanelState:
    """The state from an open checkpoint file"""
    # checkpoints saved before the RMSprop settings existed ran torch's default decay (0.99: beta 0.01)
    beta, eps = float(meta.get("rmsprop_beta", TORCH_RMSPROP_BETA)), float(meta.get("rmsprop_eps", RMSPROP_EPS))
    params, optimizer = _load_optimizer(data, "", meta["optimizer"], meta["params"], meta["buffers"], beta, eps)
    optimizer.steps = int(meta["optimizer_steps"])
    generators = [_tensor(row) for row in data["generators"]]
    return PanelState(
        dice=_dice_state(data, meta),
        iteration=int(meta["iteration"]),
        ids=_tensor(data["ids"]),
        params=params,
        optimizer=optimizer,
        generator_states=generators,
        agents={key: np.array(data[f"agents.{key}"]) for key in meta["agents"]},
        curves={key: np.array(data[f"curves.{key}"]) for key in meta["curves"]},
        agent_steps=int(meta["agent_steps"]),
        agent_steps_skipped=int(meta["agent_steps_skipped"]),
        wall_s=float(meta["wall_s"]),
        resumed_at=tuple(int(i) for i in meta.get("resumed_at", ())),  # absent from files saved before it existed
    )


def _load_optimizer(
    data: Any,
    prefix: str,
    name: str,
    keys: list[str],
    buffers: list[str],
    rmsprop_beta: float = TORCH_RMSPROP_BETA,
    rmsprop_eps: float = RMSPROP_EPS,
) -> tuple[Params, BatchedOptimizer]:
    """The parameters and optimiser :func:`_optimizer_arrays` wrote under ``prefix``"""
    params = {key: _tensor(data[f"{prefix}param.{key}"]) for key in keys}
    optimizer = BatchedOptimizer(name, _tensor(data[f"{prefix}opt.step_sizes"]), params, rmsprop_beta, rmsprop_eps)
    if f"{prefix}opt.agent_steps" in data:
        optimizer.agent_steps = _tensor(data[f"{prefix}opt.agent_steps"])
    optimizer.state = {buffer: {key: _tensor(data[f"{prefix}opt.{buffer}.{key}"]) for key in params} for buffer in buffers}
    return params, optimizer


def _dice_state(data: Any, meta: dict[str, Any]) -> "DiceState | None":
    """PPODICE's part of a state, or None (the file of another algorithm)"""
    if "dice_params" not in meta:
        return None
    from sb3_ppodice.stepsize.batched.dice import DiceState

    disc, optimizer = _load_optimizer(data, "dice.", "adam", meta["dice_params"], meta["dice_buffers"])
    generators = []
    for row in data["dice.generators"]:
        generator = th.Generator()
        generator.set_state(_tensor(row))
        generators.append(generator)
    return DiceState(disc, optimizer, _tensor(data["dice.lam"]), generators)
