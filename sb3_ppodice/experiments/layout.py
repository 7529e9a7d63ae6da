"""
The run and sweep folder contract: file names, atomic JSON, the locks, the plan. A sweep folder holds ``plan.json``,
``sweep.yml``, ``command.txt``, ``.sweep.lock`` (held by its one runner) and a folder per run (``run.json``,
``status.json``, ``progress.json``, ``result.json``, ``.lock``, ...), ``ok`` or ``failed`` once its result says so.
"""

import contextlib
import fcntl
import json
import os
import shlex
import shutil
import sys
import time
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_ppodice.experiments.spec import RunSpec

__all__ = [
    "CHECKPOINT_POINTER",
    "CHECKPOINT_PREFIX",
    "COMMAND_NAME",
    "LOCK_NAME",
    "PLAN_NAME",
    "PROGRESS_NAME",
    "RESULT_NAME",
    "RUN_NAME",
    "SPEC_COPY_NAME",
    "STATUS_NAME",
    "SWEEP_LOCK_NAME",
    "Checkpoint",
    "FolderInUse",
    "SweepBusy",
    "atomic_write_json",
    "classify",
    "command_line",
    "empty_run_folder",
    "latest_checkpoint",
    "load_plan",
    "lock_file",
    "read_json",
    "sweep_lock",
    "write_plan",
]

RUN_NAME = "run.json"
RESULT_NAME = "result.json"
#: A finished run's model (and each checkpoint's)
MODEL_NAME = "model.zip"
STATUS_NAME = "status.json"
PROGRESS_NAME = "progress.json"
LOCK_NAME = ".lock"
PLAN_NAME = "plan.json"
SPEC_COPY_NAME = "sweep.yml"
COMMAND_NAME = "command.txt"
SWEEP_LOCK_NAME = ".sweep.lock"
#: A run's mid-run checkpoints (:mod:`~sb3_ppodice.experiments.checkpoint`): ``checkpoint-<timesteps>/`` and its pointer
CHECKPOINT_POINTER = "checkpoint.json"
CHECKPOINT_PREFIX = "checkpoint-"


class FolderInUse(RuntimeError):
    """Another live process holds the run folder's lock."""


class SweepBusy(RuntimeError):
    """Another runner holds the sweep folder."""


def atomic_write_json(path: Path, data: Mapping[str, Any]) -> None:
    """
    Write JSON atomically (temporary file in the same folder, fsync, rename): readers see the old or the new file.

    :param path: Destination
    :param data: JSON-serialisable mapping
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as handle:
        json.dump(data, handle, indent=2, sort_keys=True, default=str)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def read_json(path: Path) -> dict[str, Any] | None:
    """
    :param path: A JSON file
    :return: Its content, or None if it is missing or unreadable (e.g. truncated)
    """
    try:
        with open(path) as handle:
            data = json.load(handle)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def lock_file(path: Path, busy: Exception, wait: float = 0.0) -> int:
    """
    Take an exclusive ``flock`` on ``path`` (created; released by the kernel when the holder dies).

    :param busy: Raised (from None) when a live process still holds it after ``wait`` seconds
    :param wait: Seconds to keep trying
    :return: The locked file descriptor
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    deadline = time.monotonic() + wait
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except BlockingIOError:
            if time.monotonic() >= deadline:
                os.close(fd)
                raise busy from None
            time.sleep(0.02)


def check_out_dir(out_dir: Path) -> None:
    """
    Refuse an output folder that cannot be written, before anything is made (nothing is created here).

    :param out_dir: The sweep folder (it may not exist yet)
    :raises ValueError: Naming ``--out``, the path and why: a file is in the way, or the folder (or its nearest
        existing parent) is not writable
    """
    existing = out_dir
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"--out {str(out_dir)!r}: {str(existing)!r} is a file, not a folder; choose another --out")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"--out {str(out_dir)!r}: {str(existing)!r} is not writable; choose a writable --out")


@contextlib.contextmanager
def sweep_lock(out_dir: Path) -> Iterator[None]:
    """
    One runner per sweep folder.

    :param out_dir: The sweep folder (created)
    :raises SweepBusy: If another live runner holds it
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    busy = SweepBusy(f"another runner is using {out_dir} (its {SWEEP_LOCK_NAME} is held); wait for it or stop it")
    fd = lock_file(out_dir / SWEEP_LOCK_NAME, busy)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        os.close(fd)


@dataclass(frozen=True)
class Checkpoint:
    """
    A saved checkpoint of a run folder.

    :param path: Its folder (``checkpoint-<timesteps>``)
    :param timesteps: Timesteps trained when it was saved
    :param segment: The segment that saved it (0: the run's first process)
    :param seconds: Seconds of training behind it, over all segments (what the run's wall time adds up)
    :param resumed_from: The boundaries the segments before it resumed from
    """

    path: Path
    timesteps: int
    segment: int
    seconds: float
    resumed_from: tuple[int, ...]


def _complete_zip(path: Path) -> bool:
    """:return: Whether ``path`` is a readable SB3 model zip whose members all pass their CRC check (``is_zipfile``
    is not enough: the torch files inside are zips too, and a file cut short still holds their end records)"""
    try:
        with zipfile.ZipFile(path) as archive:
            return {"data", "policy.pth"} <= set(archive.namelist()) and archive.testzip() is None
    except (OSError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, ValueError):
        return False


def latest_checkpoint(folder: Path, run_id: str) -> Checkpoint | None:
    """
    :param folder: A run folder
    :param run_id: The run it must belong to (a folder reused for another run is not resumed)
    :return: Its latest complete checkpoint, or None
    """
    pointer = read_json(folder / CHECKPOINT_POINTER)
    if pointer is None or pointer.get("run_id") != run_id:
        return None
    path = folder / str(pointer.get("dir", ""))
    if not path.name.startswith(CHECKPOINT_PREFIX) or not (path / "state.pkl").is_file():
        return None
    if not _complete_zip(path / MODEL_NAME):  # missing or cut short: start over rather than fail on every retry
        return None
    return Checkpoint(
        path,
        int(pointer["timesteps"]),
        int(pointer["segment"]),
        float(pointer["seconds"]),
        tuple(int(t) for t in pointer.get("resumed_from", ())),
    )


def empty_run_folder(folder: Path, run: RunSpec, keep: Sequence[str]) -> Checkpoint | None:
    """
    Empty a run folder for a new start, but keep its latest checkpoint when it has one of this run.

    :param folder: The run folder (locked by the caller)
    :param run: The run about to start there (checkpoints only kept when it takes them)
    :param keep: Names never removed (the lock file)
    :return: The checkpoint kept (the run will resume from it), or None
    """
    checkpoint = latest_checkpoint(folder, run.run_id) if run.checkpoint_freq else None
    kept = set(keep) | ({CHECKPOINT_POINTER, checkpoint.path.name} if checkpoint is not None else set())
    for entry in folder.iterdir():
        if entry.name in kept:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
    return checkpoint


def classify(folder: Path) -> str:
    """
    :param folder: A run folder
    :return: ``"ok"``, ``"failed"``, ``"unfinished"`` (folder without a readable result) or ``"missing"``
    """
    if not folder.is_dir():
        return "missing"
    result = read_json(folder / RESULT_NAME)
    if result is None:
        return "unfinished"
    return "ok" if result.get("status") == "ok" else "failed"


def write_plan(
    out_dir: Path,
    runs: Sequence[RunSpec],
    spec_text: str | None,
    command: str,
    settings: Mapping[str, Any] | None = None,
    planned: Sequence[RunSpec] | None = None,
) -> None:
    """
    Record the sweep's plan (every run's spec and the analysis settings), the spec file and the command.

    :param out_dir: The sweep folder
    :param runs: The runs
    :param spec_text: The spec file's text, copied to ``sweep.yml``
    :param command: The command line
    :param settings: The spec's analysis settings (thresholds, comparisons, bootstrap), read by the report
    :param planned: Every run of the spec, when only some of them run now (``sweep run --only``): the plan, and so
        the report, counts them all
    """
    runs = runs if planned is None else planned
    out_dir.mkdir(parents=True, exist_ok=True)
    if spec_text is not None:
        (out_dir / SPEC_COPY_NAME).write_text(spec_text)
    (out_dir / COMMAND_NAME).write_text(command + "\n")
    plan = {"runs": [run.to_dict() for run in runs], "sweep": dict(settings or {}), "created": time.time()}
    atomic_write_json(out_dir / PLAN_NAME, plan)


def load_plan(out_dir: Path) -> tuple[list[RunSpec], dict[str, Any]]:
    """
    :param out_dir: A sweep folder
    :return: ``(runs, sweep settings)`` from its ``plan.json``
    :raises FileNotFoundError: If the folder holds no plan
    :raises ValueError: If its plan.json is damaged (no list of runs, or an entry that does not parse)
    """
    plan = read_json(Path(out_dir) / PLAN_NAME)
    if plan is None:
        raise FileNotFoundError(f"{out_dir} holds no readable {PLAN_NAME}: is it a sweep folder (sweep run --out DIR)?")
    if not isinstance(plan.get("runs"), list):
        raise ValueError(f"{Path(out_dir) / PLAN_NAME} is damaged: it has no list of runs (rerun `sweep run` to rewrite it)")
    try:
        return [RunSpec.from_dict(run) for run in plan["runs"]], dict(plan.get("sweep", {}))
    except (TypeError, KeyError, AttributeError) as error:
        raise ValueError(f"{Path(out_dir) / PLAN_NAME} is damaged: a run entry does not parse ({error})") from None


def command_line(argv: Sequence[str] | None = None) -> str:
    """
    :param argv: The process's arguments (default: ``sys.argv``)
    :return: The command as a user would type it: ``sb3-ppodice sweep run ...``, also when it ran as
        ``python -m sb3_ppodice.experiments.cli`` (whose ``argv[0]`` is the module's file)
    """
    argv = list(sys.argv if argv is None else argv) or [""]
    program = Path(argv[0]).name
    if program in ("cli.py", "__main__.py", "-c", ""):
        program = "sb3-ppodice"
    return shlex.join([program, *argv[1:]])
