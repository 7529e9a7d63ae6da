"""
One training run: :func:`train_one` and the subprocess the runners start (``python -m sb3_ppodice.experiments.train
FOLDER``). It writes ``run.json``, ``config.yml``, ``command.txt``, ``versions.json``, ``status.json``, then while
training ``monitor/``, ``progress.csv`` / ``.json``, ``evaluations.npz`` and the diagnostics and stopping CSVs, then
``model.zip``, and ``result.json`` last (``stdout.txt`` / ``stderr.txt`` come from the runner).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import platform
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import yaml

from sb3_ppodice.experiments.layout import (
    LOCK_NAME,
    MODEL_NAME,
    PROGRESS_NAME,
    RESULT_NAME,
    RUN_NAME,
    STATUS_NAME,
    FolderInUse,
    atomic_write_json,
    lock_file,
    read_json,
)
from sb3_ppodice.experiments.spec import RunSpec

__all__ = ["main", "package_versions", "train_one"]

ERROR_TAIL_CHARS = 4000


def package_versions() -> dict[str, str]:
    """:return: Versions of Python, the platform and the packages that shape a run"""
    versions = {"python": platform.python_version(), "platform": platform.platform()}
    from importlib import metadata

    for name in ("sb3-ppodice", "stable-baselines3", "torch", "gymnasium", "numpy", "mujoco", "box2d-py", "box2d", "rl_zoo3"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            versions[name] = metadata.version(name)
    return versions


def _progress_callback(folder: Path, total: int) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressFile(BaseCallback):
        """Write ``progress.json`` (timesteps done) at most once a second, for the runner's live display."""

        _last = 0.0
        checkpoint_exclude = ("_last",)  # a time.monotonic() reading: meaningless in another process

        def _on_step(self) -> bool:
            now = time.monotonic()
            if now - self._last >= 1.0:
                self._last = now
                self._write()
            return True

        def _on_training_end(self) -> None:
            self._write()

        def _write(self) -> None:
            atomic_write_json(
                folder / PROGRESS_NAME, {"timesteps": int(self.num_timesteps), "total": total, "time": time.time()}
            )

    return ProgressFile()


def train_one(run: RunSpec, folder: str | Path) -> dict[str, Any]:
    """
    Train one run into ``folder`` (all but ``result.json``, which the subprocess and the runners write).

    :param run: The run (frozen)
    :param folder: Its folder (created)
    :return: Summary: timesteps trained, seconds in ``learn()`` (training and evaluation), seconds in this
        function, diagnostics note
    """
    import torch as th
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import unwrap_vec_normalize

    from sb3_ppodice.experiments import checkpoint, integration

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(1)
    start = time.time()
    atomic_write_json(folder / RUN_NAME, run.to_dict())
    config = {"run_id": run.run_id, "algo": run.algo, "algo_class": run.algo_class, "env_id": run.env_id, "seed": run.seed}
    config.update(n_timesteps=run.n_timesteps, hyperparams=run.hyperparams, source=run.hyperparams_source)
    (folder / "config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
    command = " ".join(sys.argv) if sys.argv and sys.argv[0] else "train_one (in-process)"
    (folder / "command.txt").write_text(command + "\n" + os.environ.get("SB3_PPODICE_SWEEP_COMMAND", "") + "\n")
    atomic_write_json(folder / "versions.json", package_versions())
    atomic_write_json(folder / STATUS_NAME, {"status": "running", "pid": os.getpid(), "host": platform.node(), "start": start})

    resumed = checkpoint.latest(folder, run.run_id) if run.checkpoint_freq else None
    progress_rows = checkpoint.restore_files(folder, resumed) if resumed is not None else ""
    model, env, eval_env, entry_callbacks = integration.build_training(
        run.algo_class, run.env_id, run.hyperparams, run.seed, str(checkpoint.monitor_dir(folder, resumed))
    )
    if resumed is not None:
        model, env = checkpoint.resume(integration.algorithm_class(run.algo_class), resumed, env, eval_env, run.seed)
        print(f"[train_one] {run.run_id}: resuming from {resumed.path.name}", flush=True)
    model.set_logger(configure(str(folder), ["csv"]))
    checkpoint.prefill_progress(model, progress_rows)
    callbacks = [
        EvalCallback(
            eval_env,
            n_eval_episodes=run.evaluation.n_episodes,
            eval_freq=max(1, run.evaluation.freq // env.num_envs),
            log_path=str(folder),
            deterministic=run.evaluation.deterministic,
            verbose=0,
            warn=False,
        ),
        _progress_callback(folder, run.n_timesteps),
        *entry_callbacks,  # the entry's own `callback` key, as the zoo instantiates it
    ]
    note = "diagnostics off"
    if run.diagnostics:
        diagnostics, note = integration.diagnostics_callback(folder)
        callbacks.append(diagnostics)
    stop_callbacks = _stopping_callbacks(run, folder)
    callbacks.extend(stop_callbacks)
    if run.checkpoint_freq:  # last: it copies what the others wrote at the boundary
        saver = checkpoint.CheckpointCallback(
            folder, run.run_id, run.checkpoint_freq, callbacks, resumed, lambda: time.time() - start
        )
        callbacks.append(saver)
    print(f"[train_one] {run.run_id}: {note}", flush=True)
    learn_start = time.time()
    done = resumed.timesteps if resumed is not None else 0
    model.learn(total_timesteps=run.n_timesteps - done, callback=CallbackList(callbacks), reset_num_timesteps=done == 0)
    summary: dict[str, Any] = {"timesteps": int(model.num_timesteps), "learn_seconds": time.time() - learn_start}
    if resumed is not None:  # the seconds behind the checkpoint: run_child adds them to the wall time
        summary["resumed_from"] = [*resumed.resumed_from, resumed.timesteps]
        summary["seconds_before_resume"] = resumed.seconds
    if stop_callbacks:  # what the stopping rules saw: reached or not, where, and how long the run was
        lower_bound, cap = stop_callbacks
        summary["stopping"] = {
            **run.stopping,
            "reached": bool(lower_bound.reached),
            "threshold_timestep": lower_bound.threshold_timestep,
            "threshold_iteration": lower_bound.threshold_iteration,
            "lower_bound": float(lower_bound.lower_bound),
            "iterations": int(cap.completed),
            "timesteps": int(model.num_timesteps),
        }
    model.save(folder / MODEL_NAME)
    vec_normalize = unwrap_vec_normalize(env)  # below the frame stack, where there is one
    if vec_normalize is not None:
        vec_normalize.save(str(folder / "vecnormalize.pkl"))
    env.close()
    eval_env.close()
    checkpoint.remove(folder)  # the run is complete: its checkpoints (model zips) are not results
    return {**summary, "train_seconds": time.time() - start, "diagnostics": note}


def _stopping_callbacks(run: RunSpec, folder: Path) -> list[Any]:
    """A step-size study run's stopping rules: the return lower bound (its CSV in the folder) and the iteration cap."""
    if not run.stopping:
        return []
    from sb3_ppodice.common.callbacks import StopTrainingOnMaxIterations, StopTrainingOnRewardLowerBound

    lower_bound = StopTrainingOnRewardLowerBound(
        float(run.stopping["threshold"]),
        int(run.stopping["n_episodes"]),
        csv_path=str(folder / "reward_lower_bound.csv"),
    )
    cap = run.stopping.get("max_iterations")
    return [lower_bound, StopTrainingOnMaxIterations(int(cap) if cap else 2**62)]


def _gone(pid: int | None) -> bool:
    try:
        if pid is not None:
            os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass
    return False


def _die_with_parent(parent_pid: int, runner_pid: int | None = None) -> None:
    """Die with the parent (even by SIGKILL: ``PR_SET_PDEATHSIG`` on Linux) and a watchdog on it and the runner."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent_pid or _gone(runner_pid):
        os._exit(3)

    def watchdog() -> None:
        while os.getppid() == parent_pid and not _gone(runner_pid):
            time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=watchdog, name="parent-watchdog", daemon=True).start()


def run_child(folder: Path, parent_pid: int | None, lock_fd: int | None, runner_pid: int | None = None) -> int:
    """
    Body of the subprocess: lock the folder, train, write ``result.json`` (ok or failed with the error tail).

    :param folder: The run folder (holding ``run.json``)
    :param parent_pid: The parent's pid (die with it), or None
    :param lock_fd: Inherited locked descriptor, or None to lock here
    :param runner_pid: The runner's pid when it is not the parent (fork server): die with it too
    :return: Exit code (0 ok, 1 failed, 2 folder in use)
    """
    if parent_pid is not None:
        _die_with_parent(parent_pid, runner_pid)
    start = time.time()
    if lock_fd is None:  # the runner releases the lock just after starting the run: wait for it
        try:
            lock_fd = lock_file(
                folder / LOCK_NAME, FolderInUse(f"{folder} is in use by another process (its lock is held)"), 10.0
            )
        except FolderInUse as error:
            print(error, file=sys.stderr, flush=True)
            return 2
    try:
        data = read_json(folder / RUN_NAME)
        if data is None:
            raise FileNotFoundError(f"{folder / RUN_NAME} is missing or unreadable")
        run = RunSpec.from_dict(data)
        result: dict[str, Any]
        try:
            result = {"status": "ok", "error": None, "error_tail": "", **train_one(run, folder)}
        except BaseException as error:
            tail = traceback.format_exc()[-ERROR_TAIL_CHARS:]
            print(tail, file=sys.stderr, flush=True)
            result = {"status": "failed", "error": f"{type(error).__name__}: {error}", "error_tail": tail}
        # a resumed run: the seconds behind its checkpoint too (not those lost after it)
        previous = float(result.get("seconds_before_resume", 0.0))
        result.update(run_id=run.run_id, wall_time_s=previous + time.time() - start, pid=os.getpid(), end=time.time())
        atomic_write_json(folder / RESULT_NAME, result)
        return 0 if result["status"] == "ok" else 1
    finally:
        os.close(lock_fd)


def forked_main(folder: str, runner_pid: int, command_line: str) -> None:
    """
    Entry point of a run forked by the runner's fork server: own session, stdout/stderr into the run folder.

    :param folder: The run folder
    :param runner_pid: The runner's pid
    :param command_line: The sweep command, recorded in ``command.txt``
    """
    os.setsid()
    path = Path(folder)
    for fd, name in ((1, "stdout.txt"), (2, "stderr.txt")):
        handle = os.open(path / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(handle, fd)
        os.close(handle)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    os.environ["SB3_PPODICE_SWEEP_COMMAND"] = command_line
    sys.argv = [f"<forked by the sweep runner {runner_pid}>", folder]
    code = 1
    try:
        code = run_child(path, parent_pid=os.getppid(), lock_fd=None, runner_pid=runner_pid)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def main(argv: list[str] | None = None) -> int:
    """
    ``python -m sb3_ppodice.experiments.train FOLDER [--parent-pid PID] [--lock-fd FD]``

    :param argv: Arguments (default: ``sys.argv[1:]``)
    :return: Exit code
    """
    parser = argparse.ArgumentParser(description="Train one run of a sweep (started by the runner).")
    parser.add_argument("folder", type=Path, help="run folder holding run.json")
    parser.add_argument("--parent-pid", type=int, default=None, help="die when this process dies")
    parser.add_argument("--lock-fd", type=int, default=None, help="inherited descriptor holding the folder lock")
    args = parser.parse_args(argv)
    return run_child(args.folder, args.parent_pid, args.lock_fd)


if __name__ == "__main__":
    sys.exit(main())
