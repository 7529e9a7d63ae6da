"""
Mid-run checkpoints, so that a long run (BipedalWalker's 5M steps: longer than a sitting) survives an interruption.

A run with ``checkpoint_freq > 0`` saves, at the first update boundary after every ``checkpoint_freq`` timesteps,
a folder ``checkpoint-<timesteps>/`` in its run folder, then points ``checkpoint.json`` at it and removes the older
one. The folder holds what :func:`resume` needs to go on as if the run had not stopped at that boundary:

* ``model.zip`` (SB3's save: parameters and optimiser states, ``num_timesteps``, the schedules' progress) and, when
  there is one, ``vecnormalize.pkl`` and ``replay_buffer.pkl``;
* ``state.pkl``: the global random states (Python, NumPy, torch), the random generators the model keeps outside its
  zip (PPODICE's discriminator sampling), the observation statistics of ``VecNormalize`` (the resumed envs' reset
  would add to them), the episode-info buffer behind ``rollout/ep_rew_mean``, the values
  recorded but not yet written to ``progress.csv`` (the last update's ``train/*``), and each callback's counters and
  generators (the evaluation schedule keeps its phase);
* ``files/``: copies of the run's growing files as they were at the boundary (``progress.csv``, ``diagnostics.csv``,
  ``evaluations.npz`` and ``monitor/``), which replace whatever the interrupted process wrote after it.

What a resumed run does *not* reproduce: the episodes running at the boundary restart (the envs are reset and
reseeded with ``seed + timesteps``, the evaluation env with ``seed + 10_000 + timesteps``), so a resumed run is not
bit-identical to an uninterrupted one after the boundary; it is identical up to it. The Monitor files of the
segment resumed at ``T`` timesteps go to ``monitor/from_<T>/``
(:func:`~sb3_ppodice.experiments.collect.read_monitor_curve` counts their episodes on from ``T``),
``time/iterations``, ``time/time_elapsed`` and ``time/fps`` in ``progress.csv`` count within a segment, and
``result.json`` lists the boundaries the run resumed from.

What is restored of each callback: its random generators and its plain numeric attributes (counters, flags, best
values), never strings or paths (the folder may have moved), nor the names a callback lists in its
``checkpoint_exclude`` attribute (e.g. a wall-clock time).

Not covered (not used by the shipped sweeps): gSDE's exploration matrix with ``sde_sample_freq=-1`` (redrawn at
the boundary), and an off-policy replay buffer with ``optimize_memory_usage=True`` (the reset at the boundary
overwrites the last transition's next observation).
"""

from __future__ import annotations

import copy
import os
import pickle
import random
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.logger import CSVOutputFormat
from stable_baselines3.common.vec_env import VecEnv, unwrap_vec_normalize

from sb3_ppodice.experiments.config import load_normalization
from sb3_ppodice.experiments.layout import CHECKPOINT_POINTER as POINTER_NAME
from sb3_ppodice.experiments.layout import CHECKPOINT_PREFIX as PREFIX
from sb3_ppodice.experiments.layout import MODEL_NAME, Checkpoint, atomic_write_json
from sb3_ppodice.experiments.layout import latest_checkpoint as latest

__all__ = [
    "POINTER_NAME",
    "Checkpoint",
    "CheckpointCallback",
    "latest",
    "monitor_dir",
    "prefill_progress",
    "remove",
    "restore_files",
    "resume",
]

#: The run files that grow while it trains, restored from the checkpoint's copies on resume
GROWING_FILES = ("progress.csv", "diagnostics.csv", "evaluations.npz")
MONITOR = "monitor"
_SIMPLE = (bool, int, float)
_NOT_RESTORED = frozenset({"verbose", "model", "parent", "logger", "locals", "globals"})


def remove(folder: Path) -> None:
    """Remove a finished run's checkpoints and their pointer."""
    (folder / POINTER_NAME).unlink(missing_ok=True)
    _remove_checkpoints(folder)
    for partial in folder.glob(f".{PREFIX}*.partial"):
        shutil.rmtree(partial, ignore_errors=True)


def _remove_checkpoints(folder: Path, keep: str | None = None) -> None:
    """Remove the folder's ``checkpoint-*/`` but ``keep`` (a name)."""
    for old in folder.glob(f"{PREFIX}*"):
        if old.name != keep:
            shutil.rmtree(old, ignore_errors=True)


def monitor_dir(folder: Path, checkpoint: Checkpoint | None) -> Path:
    """:return: Where the Monitor files of the segment starting from ``checkpoint`` go"""
    return folder / MONITOR if checkpoint is None else folder / MONITOR / f"from_{checkpoint.timesteps}"


def restore_files(folder: Path, checkpoint: Checkpoint) -> str:
    """
    Put the checkpoint's copies of the growing files (and ``monitor/``) back in the run folder.

    :return: The saved ``progress.csv`` text, which :func:`prefill_progress` writes once the new logger exists (SB3's
        CSV writer truncates the file it opens)
    """
    saved = checkpoint.path / "files"
    for name in GROWING_FILES:
        (folder / name).unlink(missing_ok=True)
        if name != "progress.csv" and (saved / name).is_file():
            shutil.copy2(saved / name, folder / name)
    shutil.rmtree(folder / MONITOR, ignore_errors=True)
    if (saved / MONITOR).is_dir():
        shutil.copytree(saved / MONITOR, folder / MONITOR)
    return (saved / "progress.csv").read_text() if (saved / "progress.csv").is_file() else ""


def _rng_states(obj: Any) -> dict[str, Any]:
    states: dict[str, Any] = {}
    for name, value in vars(obj).items():
        if isinstance(value, th.Generator):
            states[name] = ("torch", value.get_state())
        elif isinstance(value, np.random.Generator):
            states[name] = ("numpy", value.bit_generator.state)
    return states


def _set_rng_states(obj: Any, states: dict[str, Any]) -> None:
    for name, (kind, state) in states.items():
        value = getattr(obj, name, None)
        if kind == "torch" and isinstance(value, th.Generator):
            value.set_state(state)
        elif kind == "numpy" and isinstance(value, np.random.Generator):
            value.bit_generator.state = state


def _initial_states(model: BaseAlgorithm) -> Any:
    """:return: PPODICE's FIFO of episode-start observations (a deque), or None for other algorithms"""
    return getattr(getattr(model, "rollout_buffer", None), "_initial_states", None)


def _fsync_tree(folder: Path, recurse: bool = True) -> None:
    """Flush a folder's files (all below it with ``recurse``) and the folder entries themselves to disk."""
    for path in [*(sorted(folder.rglob("*")) if recurse else ()), folder]:
        if not (path.is_file() or path.is_dir()) or path.is_symlink():
            continue
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _callback_state(callback: BaseCallback) -> dict[str, Any]:
    """A callback's counters and flags (plain values) and its random generators."""
    excluded = _NOT_RESTORED | set(getattr(callback, "checkpoint_exclude", ()))
    simple = {k: v for k, v in vars(callback).items() if isinstance(v, _SIMPLE) and k not in excluded}
    return {"simple": simple, "rngs": _rng_states(callback)}


def _csv_writer(model: BaseAlgorithm) -> CSVOutputFormat:
    writers = [f for f in model.logger.output_formats if isinstance(f, CSVOutputFormat)]
    if len(writers) != 1 or not hasattr(writers[0], "keys") or not hasattr(writers[0], "file"):
        raise RuntimeError("a checkpointed run needs its logger to write exactly one progress.csv (SB3's CSVOutputFormat)")
    return writers[0]


class CheckpointCallback(BaseCallback):
    """
    Save a checkpoint at the first update boundary (a rollout's start) after every ``freq`` timesteps; when
    resuming, restore the states that live outside the model's zip at the first boundary, before any step.

    Put it *last* in the callback list: the other callbacks' rollout-start work (the diagnostics of the update
    just done) is then in the files it copies.

    :param folder: The run folder
    :param run_id: The run (written into the pointer)
    :param freq: Timesteps between checkpoints
    :param callbacks: The run's other callbacks, in list order (their counters are saved and restored)
    :param resumed: The checkpoint this segment resumed from, or None
    :param clock: Returns the seconds since this segment started, for the pointer's ``seconds``
    """

    def __init__(
        self,
        folder: Path,
        run_id: str,
        freq: int,
        callbacks: Sequence[BaseCallback],
        resumed: Checkpoint | None,
        clock: Callable[[], float],
    ) -> None:
        super().__init__()
        if freq < 1:
            raise ValueError(f"checkpoint freq={freq}: need a positive number of timesteps")
        self.folder = Path(folder)
        self.run_id = run_id
        self.freq = int(freq)
        self.others = list(callbacks)
        self.resumed = resumed
        self.clock = clock
        start = resumed.timesteps if resumed is not None else 0
        self._next = (start // self.freq + 1) * self.freq
        self._state: dict[str, Any] | None = None
        if resumed is not None:
            with open(resumed.path / "state.pkl", "rb") as file:
                self._state = pickle.load(file)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self._state is not None:
            self._restore(self._state)
            self._state = None
            return
        if self.num_timesteps >= self._next:
            self.save()
            self._next = (self.num_timesteps // self.freq + 1) * self.freq

    # ------------------------------------------------------------------------------------------- #
    def save(self) -> Path:
        """Write ``checkpoint-<timesteps>/``, point ``checkpoint.json`` at it, remove the older checkpoints."""
        model, timesteps = self.model, int(self.num_timesteps)
        name = f"{PREFIX}{timesteps}"
        final, partial = self.folder / name, self.folder / f".{name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        (partial / "files").mkdir(parents=True)
        model.save(partial / MODEL_NAME)
        env = model.get_vec_normalize_env()
        if env is not None:
            env.save(str(partial / "vecnormalize.pkl"))
        if getattr(model, "replay_buffer", None) is not None:
            model.save_replay_buffer(partial / "replay_buffer.pkl")  # type: ignore[attr-defined]
        logger = model.logger
        state = {
            "timesteps": timesteps,
            "random": random.getstate(),
            "numpy": np.random.get_state(),
            "torch": th.get_rng_state(),
            "model_rngs": _rng_states(model),
            "ep_info_buffer": list(model.ep_info_buffer or ()),
            "ep_success_buffer": list(model.ep_success_buffer or ()),
            "logger": {
                "values": dict(logger.name_to_value),
                "counts": dict(logger.name_to_count),
                "excluded": dict(logger.name_to_excluded),
            },
            "callbacks": [_callback_state(callback) for callback in self.others],
            # the resumed envs' reset adds their first observations to these: put them back at the boundary
            "normalization": None if env is None else (copy.deepcopy(env.obs_rms), copy.deepcopy(env.ret_rms)),
            # PPODICE's FIFO of episode-start observations (initial_states="episode_starts") lives in the rollout
            # buffer, which SB3's zip does not hold
            "initial_states": _initial_states(model),
        }
        with open(partial / "state.pkl", "wb") as file:
            pickle.dump(state, file)
        _csv_writer(model).file.flush()
        for file_name in GROWING_FILES:
            if (self.folder / file_name).is_file():
                shutil.copy2(self.folder / file_name, partial / "files" / file_name)
        if (self.folder / MONITOR).is_dir():
            shutil.copytree(self.folder / MONITOR, partial / "files" / MONITOR)
        _fsync_tree(partial)  # on disk before the pointer names it and the older checkpoint goes (a power cut)
        shutil.rmtree(final, ignore_errors=True)
        partial.rename(final)
        _fsync_tree(self.folder, recurse=False)
        before = self.resumed.seconds if self.resumed is not None else 0.0
        resumed_from = [*self.resumed.resumed_from, self.resumed.timesteps] if self.resumed is not None else []
        atomic_write_json(
            self.folder / POINTER_NAME,
            {
                "run_id": self.run_id,
                "dir": name,
                "timesteps": timesteps,
                "segment": self.resumed.segment + 1 if self.resumed is not None else 0,
                "seconds": before + float(self.clock()),
                "resumed_from": resumed_from,
            },
        )
        _remove_checkpoints(self.folder, keep=name)
        return final

    def _restore(self, state: dict[str, Any]) -> None:
        model = self.model
        if int(model.num_timesteps) != int(state["timesteps"]):
            raise RuntimeError(f"resumed at {model.num_timesteps} timesteps, the checkpoint holds {state['timesteps']}")
        random.setstate(state["random"])
        np.random.set_state(state["numpy"])
        th.set_rng_state(state["torch"])
        _set_rng_states(model, state["model_rngs"])
        env = model.get_vec_normalize_env()
        if env is not None and state["normalization"] is not None:
            env.obs_rms, env.ret_rms = copy.deepcopy(state["normalization"])
        fifo = _initial_states(model)
        if fifo is not None and state.get("initial_states") is not None:
            fifo.clear()
            fifo.extend(state["initial_states"])
        for name in ("ep_info_buffer", "ep_success_buffer"):  # SB3's zip holds them too; set them, not extend them
            buffer = getattr(model, name)
            if buffer is not None:
                buffer.clear()
                buffer.extend(state[name])
        logger = model.logger
        logger.name_to_value.update(state["logger"]["values"])
        logger.name_to_count.update(state["logger"]["counts"])
        logger.name_to_excluded.update(state["logger"]["excluded"])
        for callback, saved in zip(self.others, state["callbacks"], strict=True):
            for key, value in saved["simple"].items():
                if hasattr(callback, key):
                    setattr(callback, key, value)
            _set_rng_states(callback, saved["rngs"])
            if isinstance(callback, EvalCallback) and callback.log_path is not None:
                _restore_evaluations(callback, Path(f"{callback.log_path}.npz"))


def _restore_evaluations(callback: EvalCallback, path: Path) -> None:
    """The evaluations so far (the restored ``evaluations.npz``): the callback rewrites the whole file each time."""
    if not path.is_file():
        return
    with np.load(path) as data:
        callback.evaluations_timesteps = [int(t) for t in data["timesteps"]]
        callback.evaluations_results = [list(row) for row in data["results"]]
        callback.evaluations_length = [list(row) for row in data["ep_lengths"]]
        if "successes" in data:
            callback.evaluations_successes = [list(row) for row in data["successes"]]


def resume(model_class: type[BaseAlgorithm], checkpoint: Checkpoint, env: VecEnv, eval_env: VecEnv, seed: int) -> Any:
    """
    Load a checkpoint's model on a freshly built training env (its ``VecNormalize`` statistics too); reseed the envs.

    :param model_class: The algorithm class
    :param checkpoint: The checkpoint
    :param env: The training env as :func:`~sb3_ppodice.experiments.integration.build_training` built it
    :param eval_env: Its evaluation env
    :param seed: The run's seed
    :return: ``(model, env)``: the loaded model and the training env it runs on
    """
    path = checkpoint.path
    if unwrap_vec_normalize(env) is not None and (path / "vecnormalize.pkl").is_file():
        env, _ = load_normalization(env, path / "vecnormalize.pkl")  # anywhere in the chain (frame stack above it)
    model = model_class.load(path / MODEL_NAME, env=env, device="cpu")
    if (path / "replay_buffer.pkl").is_file():
        model.load_replay_buffer(path / "replay_buffer.pkl")  # type: ignore[attr-defined]
    # the episodes running at the boundary are lost: start new ones, not the run's first ones again
    env.seed(seed + checkpoint.timesteps)
    eval_env.seed(seed + 10_000 + checkpoint.timesteps)
    return model, env


def prefill_progress(model: BaseAlgorithm, text: str) -> None:
    """
    Write the rows of ``progress.csv`` up to the checkpoint through the new logger's CSV writer, so that its next
    rows (and any new column) follow them.

    :param model: The resumed model, its logger set
    :param text: :func:`restore_files`'s return value
    """
    if not text:
        return
    writer = _csv_writer(model)
    writer.keys = text.splitlines()[0].split(",")
    writer.file.write(text if text.endswith("\n") else text + "\n")
    writer.file.flush()
