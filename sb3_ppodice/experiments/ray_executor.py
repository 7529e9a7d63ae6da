"""
Ray executor (``pip install sb3-ppodice[ray]``): the local runner's :func:`~sb3_ppodice.experiments.runner.execute_run`
as Ray tasks, into the same folder layout: written directly when the sweep folder is shared by all nodes, or with
``return_files=True`` written in a temporary folder on the worker and sent back to the driver as an archive.
"""

from __future__ import annotations

import io
import os
import tarfile
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sb3_ppodice.experiments.layout import LOCK_NAME, RESULT_NAME, atomic_write_json
from sb3_ppodice.experiments.progress import Progress
from sb3_ppodice.experiments.runner import SweepOutcome, execute_run, open_sweep, prepare_folder
from sb3_ppodice.experiments.spec import RunSpec

__all__ = ["ray_task", "run_sweep_ray"]


def ray_task(run_data: Mapping[str, Any], folder: str | None, command_line: str) -> dict[str, Any]:
    """
    Body of a Ray task: run one run in a subprocess.

    :param run_data: ``RunSpec.to_dict()``
    :param folder: The run folder on a shared filesystem, or None to run in a temporary folder and return it
    :param command_line: The sweep command
    :return: ``{"result": result.json content, "archive": tar.gz bytes or None}``
    """
    run = RunSpec.from_dict(run_data)
    if folder is not None:
        return {"result": execute_run(run, Path(folder), command_line), "archive": None}
    with tempfile.TemporaryDirectory(prefix="sb3-ppodice-") as tmp:
        path = Path(tmp) / "run"
        result = execute_run(run, path, command_line)
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w:gz") as archive:
            for entry in sorted(path.rglob("*")):
                if entry.name != LOCK_NAME and entry.is_file():
                    archive.add(entry, arcname=str(entry.relative_to(path)))
        return {"result": result, "archive": buffer.getvalue()}


def _read_future(ray: Any, future: Any, run: RunSpec, folder: Path) -> dict[str, Any]:
    """The run's result, its returned folder unpacked; a task that raised (e.g. its node was lost) fails the run."""
    try:
        payload = ray.get(future)
        if payload["archive"] is not None:  # replace the folder's content, under its lock, result.json last
            fd = prepare_folder(run, folder)
            try:
                with tarfile.open(fileobj=io.BytesIO(payload["archive"]), mode="r:gz") as tar:
                    members = [m for m in tar.getmembers() if m.name != RESULT_NAME and not m.name.startswith(("/", ".."))]
                    tar.extractall(folder, members=members, filter="data")
                atomic_write_json(folder / RESULT_NAME, payload["result"])
            finally:
                os.close(fd)
        return dict(payload["result"])
    except Exception as error:  # every future is read: a lost task is a failed run, with its error
        folder.mkdir(parents=True, exist_ok=True)
        result: dict[str, Any] = {"status": "failed", "error": f"Ray task failed: {type(error).__name__}: {error}"[:4000]}
        result.update(run_id=run.run_id, end=time.time())
        atomic_write_json(folder / RESULT_NAME, result)
        return result


def run_sweep_ray(
    runs: list[RunSpec],
    out_dir: Path,
    address: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    num_cpus: float = 1.0,
    max_retries: int = 3,
    return_files: bool = False,
    progress: bool = True,
    command_line: str = "",
    plan: Mapping[str, Any] | None = None,
    seed_first: bool = False,
) -> SweepOutcome:
    """
    Run a sweep as Ray tasks (resumable like the local runner); a task that raises is a failed run, with its error.

    :param runs: From :func:`~sb3_ppodice.experiments.plan.expand`
    :param out_dir: The sweep folder (on the driver; shared with the workers unless ``return_files``)
    :param address: Ray cluster address (default: ``RAY_ADDRESS``, else a local instance); ignored when Ray is
        already initialised in this process
    :param workers: At most this many runs in flight (default: as many as the cluster's CPUs allow)
    :param retry_failed: Rerun runs that failed before
    :param num_cpus: CPUs reserved per run
    :param max_retries: Retries of a task whose worker died
    :param return_files: Send run folders back to the driver instead of writing to a shared filesystem
    :param progress: Show progress on stderr
    :param command_line: The sweep command
    :param plan: Keyword arguments of :func:`~sb3_ppodice.experiments.layout.write_plan` (spec_text, command, settings)
    :param seed_first: Submit every algorithm and env's first seed before any second one (see
        :func:`~sb3_ppodice.experiments.runner.open_sweep`)
    :return: What was done
    """
    try:
        import ray
    except ImportError:
        raise RuntimeError("the Ray executor needs Ray: pip install 'sb3-ppodice[ray]'") from None
    out_dir = Path(out_dir).resolve()
    with open_sweep(runs, out_dir, retry_failed, plan, seed_first) as (outcome, pending):
        started_here = not ray.is_initialized()
        if started_here:
            address = address or os.environ.get("RAY_ADDRESS")
            cpus: dict[str, Any] = {"num_cpus": workers or os.cpu_count() or 1} if address is None else {}
            ray.init(address=address, include_dashboard=False, log_to_driver=False, **cpus)
        task = ray.remote(num_cpus=num_cpus, max_retries=max_retries)(ray_task)
        in_flight: dict[Any, RunSpec] = {}
        limit = workers or len(pending) or 1
        display = Progress(pending, enabled=progress)
        try:
            while pending or in_flight:
                while pending and len(in_flight) < limit:
                    run = pending.pop(0)
                    folder = None if return_files else str(out_dir / run.run_id)
                    in_flight[task.remote(run.to_dict(), folder, command_line)] = run
                ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=1.0)
                for future in ready:
                    run = in_flight.pop(future)
                    outcome.record(run.run_id, _read_future(ray, future, run, out_dir / run.run_id))
                display.update(outcome.ok, outcome.failed, in_flight.values(), None if return_files else out_dir, bool(ready))
        except KeyboardInterrupt:
            outcome.interrupted = True
            for future in in_flight:
                ray.cancel(future, force=True)
        finally:
            display.close()
            if started_here:
                ray.shutdown()
    return outcome
