"""
Run a ``stepsize_batched`` sweep: every panel not yet finished, ``workers`` panels at a time, each in its own
process with one torch thread. A running panel saves a checkpoint every :data:`CHECKPOINT_EVERY_S` seconds
(``<out>/checkpoints/<panel>.npz``); a stopped sweep resumes each panel from its checkpoint, with the same results
as if it had not stopped, and deletes the checkpoint once the panel is written. When fewer panels are left than
workers, each panel's agents are split into shards that train side by side (:mod:`~.shards`: the same results
again), so that the last panels of a sweep use every worker. ``sb3-ppodice sweep run SPEC``
hands a spec of this kind to :func:`run_command`, and ``sb3-ppodice sweep report DIR`` a folder of this kind to
:func:`report_command`.
"""

import argparse
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from sb3_ppodice.experiments.progress import duration
from sb3_ppodice.experiments.layout import (
    SweepBusy,
    atomic_write_json,
    check_out_dir,
    command_line,
    sweep_lock,
)
from sb3_ppodice.experiments.spec import SpecError, only_algorithms
from sb3_ppodice.stepsize.batched.checkpoint import (
    CheckpointError,
    PanelState,
    load_state,
    save_state,
)
from sb3_ppodice.stepsize.batched.engine import start_state, train_panel
from sb3_ppodice.stepsize.batched.plan import plan_lines, shard_iterations, shard_plan, todo_panels
from sb3_ppodice.stepsize.batched.shards import (
    ShardError,
    load_result,
    merge_results,
    result_of,
    save_result,
    split_state,
)
from sb3_ppodice.stepsize.batched.spec import KIND, BatchedFile, BatchedSpec, Panel, load_batched_spec
from sb3_ppodice.stepsize.batched.store import (
    checkpoint_path,
    panel_done,
    shard_counts,
    shard_paths,
    write_panel,
)

__all__ = [
    "CHECKPOINT_EVERY_S",
    "SCHEMA",
    "prepare_shards",
    "report_command",
    "run_batched",
    "run_command",
    "run_panel",
    "run_shard",
    "shard_iterations",
]

#: The spec file's typed model
SCHEMA = BatchedFile

EXIT_USAGE = 2
#: Seconds between two checkpoints of a running panel
CHECKPOINT_EVERY_S = 300.0


def _periodic_saver(path: Path, panel_hash: str, every_s: float, say: Callable[[str], None]) -> Callable[[PanelState], None]:
    """:return: A ``train_panel`` checkpoint callback that saves the state to ``path`` once every ``every_s`` seconds"""
    last = time.perf_counter()

    def save(state: PanelState) -> None:
        nonlocal last
        if time.perf_counter() - last >= every_s:
            try:
                save_state(path, state, panel_hash)
            except OSError as error:  # e.g. a full disk: the panel goes on, and tries again at the next interval
                say(f"checkpoint at iteration {state.iteration} not saved: {error}")
            last = time.perf_counter()

    return save


def run_panel(spec: BatchedSpec, panel: Panel, out_dir: Path, every_s: float = CHECKPOINT_EVERY_S) -> float:
    """
    Train one panel, from its checkpoint if it has one for these settings, saving a checkpoint every ``every_s``
    seconds; write the panel and delete the checkpoint.

    :return: The panel's wall time (over every segment)
    """

    def say(line: str) -> None:
        print(f"  {panel.name}: {line}", flush=True)

    path, panel_hash = checkpoint_path(out_dir, panel), spec.panel_hash(panel)
    resume = None
    if path.is_file():
        try:
            resume = load_state(path, panel_hash)
            say(f"resuming at iteration {resume.iteration + 1} from {path}")
        except CheckpointError as error:
            say(f"starting over: {error}")
    save = _periodic_saver(path, panel_hash, every_s, say)
    result = train_panel(spec.panel_config(panel), progress=say, resume=resume, checkpoint=save)
    write_panel(out_dir, spec, panel, result)
    path.unlink(missing_ok=True)
    return result.wall_s


def _remove_shards(out_dir: Path, panel: Panel, keep: int | None = None) -> None:
    """Delete the panel's shard files (but those of a set of ``keep`` shards)."""
    for n_shards in shard_counts(out_dir, panel):
        if n_shards == keep:
            continue
        for shard in range(n_shards):
            for path in shard_paths(out_dir, panel, shard, n_shards):
                path.unlink(missing_ok=True)


def _split_point(spec: BatchedSpec, panel: Panel, out_dir: Path) -> PanelState | None:
    """:return: The state the panel's shards were split from (its checkpoint, kept until they are merged), or None"""
    path = checkpoint_path(out_dir, panel)
    if not path.is_file():
        return None
    try:
        return load_state(path, spec.panel_hash(panel))
    except CheckpointError as error:
        print(f"  {panel.name}: {error}", flush=True)
        return None


def _usable(spec: BatchedSpec, panel: Panel, out_dir: Path, shard: int, n_shards: int) -> bool:
    checkpoint, finished = shard_paths(out_dir, panel, shard, n_shards)
    panel_hash = spec.panel_hash(panel)
    try:
        if finished.is_file():
            load_result(finished, panel_hash)
        else:
            load_state(checkpoint, panel_hash)
        return True
    except (CheckpointError, ShardError):
        return False


def prepare_shards(spec: BatchedSpec, panel: Panel, out_dir: Path, n_shards: int) -> int:
    """
    Make sure every shard of the panel has a usable file. A set on disk is kept (its count wins over ``n_shards``),
    and each of its missing or unusable shards is written again from the split point, exactly as the split wrote
    it. Without a set, the panel's checkpoint is split; without one, its start, which is saved as the panel's
    checkpoint first. The split point stays until the shards are merged; if it is lost while a shard needs it, the
    panel starts over.

    :return: The number of shards
    """
    counts = shard_counts(out_dir, panel)
    n_shards = counts[-1] if counts else n_shards
    _remove_shards(out_dir, panel, keep=n_shards)
    broken = [shard for shard in range(n_shards) if not _usable(spec, panel, out_dir, shard, n_shards)]
    if not broken:
        return n_shards
    panel_hash = spec.panel_hash(panel)
    base = _split_point(spec, panel, out_dir)
    if base is None:
        if len(broken) < n_shards:
            print(f"  {panel.name}: the shards' split point is lost: the panel starts over", flush=True)
        _remove_shards(out_dir, panel)
        base = start_state(spec.panel_config(panel))
        save_state(checkpoint_path(out_dir, panel), base, panel_hash)
        broken = list(range(n_shards))
    elif counts:
        for shard in broken:
            print(
                f"  {panel.name}: shard {shard + 1} of {n_shards} unusable: it starts again from the split point", flush=True
            )
    parts = split_state(base, n_shards)
    for shard in broken:
        checkpoint, finished = shard_paths(out_dir, panel, shard, n_shards)
        finished.unlink(missing_ok=True)
        save_state(checkpoint, parts[shard], panel_hash)
    return n_shards


def run_shard(
    spec: BatchedSpec, panel: Panel, out_dir: Path, shard: int, n_shards: int, every_s: float = CHECKPOINT_EVERY_S
) -> float:
    """
    Train one shard from its checkpoint (:func:`prepare_shards` writes it), saving a checkpoint every ``every_s``
    seconds; write its result and delete its checkpoint. A shard already finished is left as it is.

    :return: The shard's wall time (over every segment of the panel)
    """
    name = f"{panel.name} [shard {shard + 1}/{n_shards}]"

    def say(line: str) -> None:
        print(f"  {name}: {line}", flush=True)

    path, finished = shard_paths(out_dir, panel, shard, n_shards)
    panel_hash = spec.panel_hash(panel)
    if finished.is_file():
        try:
            return load_result(finished, panel_hash).wall_s
        except ShardError as error:
            say(f"{error}: training it again")
            finished.unlink()
    try:
        state = load_state(path, panel_hash)
    except CheckpointError as error:  # e.g. damaged since prepare_shards: the split point again
        base = _split_point(spec, panel, out_dir)
        if base is None:
            raise CheckpointError(
                f"{error}, and the split point is lost: run the sweep again to start the panel over"
            ) from error
        say(f"{error}: starting from the split point")
        state = split_state(base, n_shards)[shard]
    if state.iteration > 0:
        say(f"resuming at iteration {state.iteration + 1} with {len(state.ids)} agents training")
    save = _periodic_saver(path, panel_hash, every_s, say)
    if len(state.ids):
        result = train_panel(spec.panel_config(panel), progress=say, resume=state, checkpoint=save)
    else:
        result = result_of(state)
    save_result(finished, result, panel_hash)
    path.unlink(missing_ok=True)
    return result.wall_s


def _merge_shards(spec: BatchedSpec, panel: Panel, out_dir: Path, n_shards: int) -> float:
    """
    Write the panel from its finished shards, then delete their files and the split point's checkpoint.

    :return: The panel's wall time
    :raises ShardError: If a shard's result cannot be read (its files stay; the next run trains that shard again)
    """
    panel_hash = spec.panel_hash(panel)
    result = merge_results([load_result(shard_paths(out_dir, panel, i, n_shards)[1], panel_hash) for i in range(n_shards)])
    write_panel(out_dir, spec, panel, result)
    _remove_shards(out_dir, panel)
    checkpoint_path(out_dir, panel).unlink(missing_ok=True)
    return result.wall_s


def _clean_finished(spec: BatchedSpec, out_dir: Path) -> None:
    """Delete what a stop between writing a panel and deleting its files left behind."""
    for panel in spec.panels:
        if panel_done(out_dir, spec, panel):
            _remove_shards(out_dir, panel)
            checkpoint_path(out_dir, panel).unlink(missing_ok=True)


def _run_panel(payload: tuple[BatchedSpec, Panel, str, int, int]) -> tuple[str, int, float]:
    import torch as th

    th.set_num_threads(1)
    spec, panel, out_dir, shard, n_shards = payload
    if n_shards == 1:
        return panel.name, shard, run_panel(spec, panel, Path(out_dir))
    return panel.name, shard, run_shard(spec, panel, Path(out_dir), shard, n_shards)


def _init_worker(parent: int) -> None:
    """Pool workers ignore Ctrl-C (the parent stops them) and exit when the parent is gone, even if it was killed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(2.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def run_batched(
    spec: BatchedSpec,
    out_dir: Path,
    workers: int,
    command: str = "",
    spec_text: str | None = None,
    log: Callable[[str], None] = print,
) -> list[str]:
    """
    Run every unfinished panel; finished panels are kept. Interrupting stops the running panels, which rerun next time.

    :return: The names of the panels computed now
    """
    with sweep_lock(out_dir):
        if spec_text is not None:
            (out_dir / "sweep.yml").write_text(spec_text)
        spec_payload: dict[str, Any] = {"kind": KIND, **asdict(spec)}
        atomic_write_json(out_dir / "plan.json", {"sweep": spec_payload, "command": command, "created": time.time()})
        todo = todo_panels(spec, out_dir)
        _clean_finished(spec, out_dir)
        log(f"{len(spec.panels) - len(todo)} panels finished before, {len(todo)} to run with {workers} worker(s)")
        done: list[str] = []
        if not todo:
            return done
        # fewer panels than workers: split them, so every worker trains; a panel already in shards stays in them
        shards = shard_plan(spec, out_dir, todo, workers)
        for panel in todo:
            if shards[panel.name] > 1:
                shards[panel.name] = prepare_shards(spec, panel, out_dir, shards[panel.name])
                log(f"  {panel.name}: in {shards[panel.name]} shards")
        tasks = [
            (spec, panel, str(out_dir), shard, shards[panel.name]) for panel in todo for shard in range(shards[panel.name])
        ]
        by_name = {panel.name: panel for panel in todo}
        waiting = dict(shards)
        context = multiprocessing.get_context("spawn")
        pool_size = min(workers, len(tasks))
        with context.Pool(pool_size, initializer=_init_worker, initargs=(os.getpid(),), maxtasksperchild=1) as pool:
            started = time.perf_counter()
            for name, shard, wall in pool.imap_unordered(_run_panel, tasks):
                waiting[name] -= 1
                if waiting[name]:
                    log(f"  {name}: shard {shard + 1} of {shards[name]} finished, {duration(wall)}")
                    continue
                if shards[name] > 1:
                    try:
                        wall = _merge_shards(spec, by_name[name], out_dir, shards[name])
                    except (ShardError, OSError) as error:  # the other panels go on; this one is merged next time
                        log(f"  {name}: its shards could not be merged ({error}); run the sweep again to finish it")
                        continue
                done.append(name)
                log(f"[{len(done)}/{len(todo)}] {name}: {duration(wall)} (sweep {duration(time.perf_counter() - started)})")
        return done


def run_command(args: argparse.Namespace) -> int:
    """``sb3-ppodice sweep run SPEC`` for a spec of kind ``stepsize_batched``."""
    try:
        spec = load_batched_spec(args.spec)
        out_dir = Path(args.out) if args.out else Path("runs") / spec.name
        left: tuple[str, ...] = ()
        if getattr(args, "only", None):
            # the algorithm list is not part of a panel's hash: the panels run now are kept by a later whole run
            wanted = only_algorithms(args.only, spec.algorithms)
            left = tuple(name for name in spec.algorithms if name not in wanted)
            spec = replace(spec, algorithms=tuple(wanted))
    except SpecError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    workers = args.workers or 1
    lines = plan_lines(spec, out_dir, workers)
    if left:
        lines.insert(1, f"  --only: the panels of {', '.join(left)} are left for a later call")
    if args.dry_run:
        print("\n".join(lines))
        print(f"  output folder: {out_dir} (nothing was written: dry run)")
        return 0
    try:
        check_out_dir(out_dir)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    print("\n".join(lines), file=sys.stderr)
    command = command_line()
    try:
        run_batched(spec, out_dir, workers, command, Path(args.spec).read_text())
    except SweepBusy as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted: unfinished panels rerun next time", file=sys.stderr)
        return 130
    if not args.no_report:
        return report_command(out_dir)
    return 0


def report_command(out_dir: Path) -> int:
    """``sb3-ppodice sweep report DIR`` for a folder of kind ``stepsize_batched``."""
    from sb3_ppodice.stepsize.batched.report import build_batched_report

    files = build_batched_report(out_dir)
    print(f"report: {files[0]} and {files[1]}")
    return 0
