"""
The local runner: each run in its own subprocess (own session / process group), at most ``workers`` at a time,
one torch/OMP thread per run, a live progress display, resumable. On Linux, runs are forked from a
pre-warmed fork server (torch and SB3 imported once per sweep), elsewhere each run is a fresh interpreter.

Safety against lost or corrupted work:

- ``result.json`` is written last and atomically; a folder without it is unfinished and is rerun from scratch
  (its content is removed first, so nothing is counted twice).
- Each run holds an exclusive ``flock`` on its folder's ``.lock`` for its whole life (inherited from the
  runner, released by the kernel when it dies); a folder whose lock is held is never touched.
- Runs die with the runner: Linux ``PR_SET_PDEATHSIG`` (also on SIGKILL; with the fork server, the server
  exits when the runner dies and its runs die with it) plus a watchdog thread on the parent and the runner;
  on SIGINT / SIGTERM the runner kills its runs' process groups before exiting.
- One runner per sweep folder (``.sweep.lock``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from sb3_ppodice.experiments import train
from sb3_ppodice.experiments.progress import Progress
from sb3_ppodice.experiments.spec import RunSpec
from sb3_ppodice.experiments.layout import (
    LOCK_NAME,
    PROGRESS_NAME,
    RESULT_NAME,
    RUN_NAME,
    FolderInUse,
    atomic_write_json,
    classify,
    lock_file,
    read_json,
    sweep_lock,
    write_plan,
)
from sb3_ppodice.experiments.train import ERROR_TAIL_CHARS

__all__ = [
    "SweepOutcome",
    "execute_run",
    "longest_first",
    "prepare_folder",
    "run_sweep",
    "select_runs",
]

_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
}


@dataclass
class SweepOutcome:
    """
    What a sweep invocation did.

    :param ok: Run ids finished in this invocation
    :param failed: Run ids failed in this invocation
    :param skipped: Already finished before (not rerun)
    :param kept_failed: Failed before and not retried (no ``--retry-failed``)
    :param interrupted: The runner was interrupted (SIGINT/SIGTERM); unfinished runs stay unfinished
    """

    ok: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    kept_failed: list[str] = field(default_factory=list)
    interrupted: bool = False

    @property
    def exit_code(self) -> int:
        """0 when every run of the sweep finished ok, 130 when interrupted, else 1."""
        if self.interrupted:
            return 130
        return 1 if self.failed or self.kept_failed else 0


def select_runs(runs: Sequence[RunSpec], out_dir: Path, retry_failed: bool) -> tuple[list[RunSpec], list[str], list[str]]:
    """
    The resume policy: finished runs are skipped, missing and unfinished ones run, failed ones run only with
    ``retry_failed`` (otherwise they are kept, reported and make the exit code non-zero).

    :param runs: The sweep's runs
    :param out_dir: The sweep folder
    :param retry_failed: Rerun failed runs
    :return: ``(to_run, skipped_ok_ids, kept_failed_ids)``
    """
    to_run, skipped, kept = [], [], []
    for run in runs:
        status = classify(out_dir / run.run_id)
        if status == "ok":
            skipped.append(run.run_id)
        elif status == "failed" and not retry_failed:
            kept.append(run.run_id)
        else:
            to_run.append(run)
    return to_run, skipped, kept


def longest_first(runs: Sequence[RunSpec], seed_first: bool = False) -> list[RunSpec]:
    """
    Order runs by estimated cost, longest first (stable): with a fixed number of workers this shortens the
    sweep (no long run left alone at the end).

    :param runs: Runs to start
    :param seed_first: Order by seed first (in the order the seeds first appear), then by cost: every
        algorithm and env gets a seed before any gets the next one
    :return: The same runs, reordered
    """
    from sb3_ppodice.experiments.integration import estimate_seconds

    costs = {run.run_id: estimate_seconds(run.algo_class, run.env_id, run.n_timesteps, run.evaluation) for run in runs}
    seed_rank: dict[int, int] = {}
    for run in runs:
        seed_rank.setdefault(run.seed, len(seed_rank))
    return sorted(runs, key=lambda run: (seed_rank[run.seed] if seed_first else 0, -costs[run.run_id]))


def prepare_folder(run: RunSpec, folder: Path) -> int:
    """
    Lock a run folder and reset it for a fresh attempt (everything but the lock file is removed), then write
    ``run.json``.

    :param run: The run
    :param folder: Its folder
    :return: The locked descriptor (to hand to the child, then close)
    :raises FolderInUse: If a live process holds the folder
    """
    folder.mkdir(parents=True, exist_ok=True)
    fd = lock_file(
        folder / LOCK_NAME, FolderInUse(f"{folder} is in use by another process (its lock is held); not touching it")
    )
    for entry in folder.iterdir():
        if entry.name == LOCK_NAME:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
    atomic_write_json(folder / RUN_NAME, run.to_dict())
    return fd


def _tail(path: Path, n_chars: int = ERROR_TAIL_CHARS) -> str:
    try:
        with open(path, "rb") as handle:
            handle.seek(0, os.SEEK_END)
            size = handle.tell()
            handle.seek(max(0, size - n_chars))
            return handle.read().decode(errors="replace")
    except OSError:
        return ""


def _finalize(run: RunSpec, folder: Path, returncode: int, start: float) -> dict[str, Any]:
    """The child's result, or a failed result written here when the child died without one (crash, kill)."""
    result = read_json(folder / RESULT_NAME)
    if result is not None:
        return result
    if returncode < 0:
        name = signal.Signals(-returncode).name if -returncode in signal.Signals._value2member_map_ else str(-returncode)
        why = f"killed by {name}" + (" (out of memory?)" if name == "SIGKILL" else "")
    else:
        why = f"exited with code {returncode} without writing {RESULT_NAME}"
    tail = _tail(folder / "stderr.txt")
    result = {"status": "failed", "error": f"run process {why}", "error_tail": tail, "returncode": returncode}
    result.update(run_id=run.run_id, wall_time_s=time.time() - start, end=time.time())
    atomic_write_json(folder / RESULT_NAME, result)
    return result


_FORKSERVER: Any = None


def _forkserver_context() -> Any:
    """The runner's fork server: started once, preloaded with torch / SB3 / the package (see ``_preload``)."""
    global _FORKSERVER
    if _FORKSERVER is None:
        import multiprocessing

        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["sb3_ppodice.experiments._preload"])
        _FORKSERVER = context
    return _FORKSERVER


def default_launcher() -> str:
    """:return: ``"forkserver"`` on Linux (runs forked from a pre-warmed process), else ``"exec"``"""
    return "forkserver" if sys.platform.startswith("linux") else "exec"


class _Child:
    """
    A started run: its process (own session, so its process group can be killed), output files and timing.

    ``launcher="exec"``: a fresh interpreter (``python -m sb3_ppodice.experiments.train``), handed the folder's
    locked descriptor. ``launcher="forkserver"``: forked from the runner's pre-warmed fork server (saves the
    interpreter start and the torch imports, a few seconds per run); the runner releases the lock as the run
    takes it.
    """

    def __init__(self, run: RunSpec, folder: Path, command_line: str, launcher: str = "exec"):
        if launcher not in ("exec", "forkserver"):
            raise ValueError(f"launcher={launcher!r}: use 'exec' or 'forkserver'")
        self.run = run
        self.folder = folder
        self.start = time.time()
        self.process: Any = None
        self.streams: list[IO[bytes]] = []
        lock_fd = prepare_folder(run, folder)
        try:
            if launcher == "forkserver":
                process = _forkserver_context().Process(
                    target=train.forked_main, args=(str(folder), os.getpid(), command_line), name=run.run_id
                )
                process.start()
                self.process = process
            else:
                self.streams = [open(folder / "stdout.txt", "wb"), open(folder / "stderr.txt", "wb")]
                env = dict(os.environ, **_THREAD_ENV, SB3_PPODICE_SWEEP_COMMAND=command_line, PYTHONUNBUFFERED="1")
                argv = [sys.executable, "-m", "sb3_ppodice.experiments.train", str(folder), "--parent-pid", str(os.getpid())]
                self.process = subprocess.Popen(
                    [*argv, "--lock-fd", str(lock_fd)],
                    stdout=self.streams[0],
                    stderr=self.streams[1],
                    env=env,
                    pass_fds=(lock_fd,),
                    start_new_session=True,
                )
        except BaseException:
            self.close()
            raise
        finally:
            os.close(lock_fd)  # exec: the child holds the lock now; forkserver: the child takes it

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    def poll(self) -> int | None:
        """:return: The exit code (negative: killed by that signal), or None while running"""
        if isinstance(self.process, subprocess.Popen):
            return self.process.poll()
        code = self.process.exitcode
        if code is not None:
            self.process.join()  # reap it (multiprocessing keeps its children until joined)
        return None if code is None else int(code)

    def wait(self) -> int:
        if isinstance(self.process, subprocess.Popen):
            return self.process.wait()
        self.process.join()
        return int(self.process.exitcode)

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(self.pid, signal.SIGKILL)  # in case it was killed before it made its own session
        self.wait()
        self.close()

    def close(self) -> None:
        for stream in self.streams:
            stream.close()
        self.streams = []

    def timesteps(self) -> int:
        data = read_json(self.folder / PROGRESS_NAME)
        return int(data["timesteps"]) if data else 0


def execute_run(run: RunSpec, folder: Path, command_line: str = "") -> dict[str, Any]:
    """
    Run one run in a subprocess and wait for it (the function the Ray executor runs as a task).

    :param run: The run
    :param folder: Its folder
    :param command_line: The sweep command, recorded in ``command.txt``
    :return: Its ``result.json``
    """
    child = _Child(run, folder, command_line, launcher="exec")
    try:
        returncode = child.wait()
    except BaseException:
        child.kill()
        raise
    child.close()
    return _finalize(run, folder, returncode, child.start)


@contextlib.contextmanager
def _interrupts_raise() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt like SIGINT, so the runner cleans up its runs on either."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_sweep(
    runs: Sequence[RunSpec],
    out_dir: Path,
    workers: int | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    command_line: str = "",
    on_result: Callable[[RunSpec, dict[str, Any]], None] | None = None,
    plan: Mapping[str, Any] | None = None,
    launcher: str | None = None,
    seed_first: bool = False,
) -> SweepOutcome:
    """
    Run a sweep locally: each run in its own subprocess, at most ``workers`` at a time. Subprocesses are
    started from this (the main) thread, so ``PR_SET_PDEATHSIG`` ties them to this process.

    :param runs: From :func:`~sb3_ppodice.experiments.plan.expand`
    :param out_dir: The sweep folder (run folders are ``out_dir / run.run_id``)
    :param workers: Concurrent runs (default: the number of cores)
    :param retry_failed: Rerun runs that failed before
    :param progress: Show the live progress display on stderr
    :param command_line: The sweep command, recorded in each run's ``command.txt``
    :param on_result: Called with each finished run's result
    :param plan: Keyword arguments of :func:`write_plan` (spec_text, command, settings), written under the lock
    :param launcher: ``"forkserver"`` (default on Linux: runs forked from a pre-warmed process) or ``"exec"``
        (a fresh interpreter per run)
    :param seed_first: Start every algorithm and env's first seed before any second one (see :func:`longest_first`)
    :return: What was done; ``exit_code`` is non-zero when any run failed
    """
    workers = workers or os.cpu_count() or 1
    launcher = launcher or default_launcher()
    if workers < 1:
        raise ValueError(f"workers={workers}: need at least 1")
    outcome = SweepOutcome()
    with sweep_lock(out_dir), _interrupts_raise():
        if plan is not None:
            write_plan(out_dir, runs, **plan)
        to_run, outcome.skipped, outcome.kept_failed = select_runs(runs, out_dir, retry_failed)
        pending = longest_first(to_run, seed_first)
        running: dict[str, _Child] = {}
        display = Progress(to_run) if progress else None
        try:
            while pending or running:
                while pending and len(running) < workers:
                    run = pending.pop(0)
                    try:
                        running[run.run_id] = _Child(run, out_dir / run.run_id, command_line, launcher)
                    except FolderInUse as error:
                        outcome.failed.append(run.run_id)
                        print(f"[sweep] {run.run_id}: {error}", file=sys.stderr)
                for run_id, child in list(running.items()):
                    returncode = child.poll()
                    if returncode is None:
                        continue
                    child.close()
                    del running[run_id]
                    result = _finalize(child.run, child.folder, returncode, child.start)
                    (outcome.ok if result.get("status") == "ok" else outcome.failed).append(run_id)
                    if result.get("status") != "ok":
                        print(f"\n[sweep] FAILED {run_id}: {result.get('error')}", file=sys.stderr)
                    if on_result is not None:
                        on_result(child.run, result)
                    if display is not None:
                        display.update(
                            len(outcome.ok), len(outcome.failed), _steps(running), outcome.ok + outcome.failed, force=True
                        )
                if display is not None:
                    display.update(len(outcome.ok), len(outcome.failed), _steps(running), outcome.ok + outcome.failed)
                time.sleep(0.2)
        except KeyboardInterrupt:
            outcome.interrupted = True
        finally:
            for child in running.values():
                child.kill()  # unfinished: no result.json, rerun next time
            if display is not None:
                display.close()
    return outcome


def _steps(running: dict[str, _Child]) -> dict[str, tuple[int, int]]:
    return {run_id: (child.timesteps(), child.run.n_timesteps) for run_id, child in running.items()}


def sweep_status(runs: Sequence[RunSpec], out_dir: Path) -> dict[str, int]:
    """
    :param runs: The sweep's runs
    :param out_dir: The sweep folder
    :return: Counts per status (ok, failed, unfinished, missing)
    """
    counts = {"ok": 0, "failed": 0, "unfinished": 0, "missing": 0}
    for run in runs:
        counts[classify(out_dir / run.run_id)] += 1
    return counts
