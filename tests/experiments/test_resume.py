"""SIGKILL the runner mid-sweep: no training process survives it; a rerun skips finished runs, completes the
others, and the report counts each run once."""

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from experiments_helpers import write_spec

from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.plan import expand, load_spec
from sb3_ppodice.experiments.report import build_report


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper does not count: it cannot write anymore)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def _lock_is_free(folder: Path) -> bool:
    fd = os.open(folder / ".lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


def test_sigkill_runner_then_resume(tmp_path):
    evaluation = {"freq": 4000, "n_episodes": 2}
    spec_path = write_spec(tmp_path, seeds=[0, 1, 2, 3], n_timesteps=8000, evaluation=evaluation, algorithms={"ppo": {}})
    runs = expand(load_spec(spec_path))
    out = tmp_path / "out"
    command = [sys.executable, "-m", "sb3_ppodice.experiments.cli", "sweep", "run", str(spec_path), "--out", str(out)]
    runner = subprocess.Popen(
        [*command, "--workers", "2", "--quiet", "--no-report"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 120
    children: dict[str, int] = {}
    while time.monotonic() < deadline and runner.poll() is None:
        done = [run for run in runs if (out / run.run_id / "result.json").is_file()]
        training = {
            run.run_id: json.loads((out / run.run_id / "status.json").read_text())["pid"]
            for run in runs
            if (out / run.run_id / "status.json").is_file() and not (out / run.run_id / "result.json").is_file()
        }
        if done and training:
            children = training
            break
        time.sleep(0.05)
    assert (
        children
    ), f"never saw a finished run next to a running one: {runner.stderr.read().decode() if runner.stderr else ''}"
    runner.send_signal(signal.SIGKILL)
    runner.wait()
    runner.stderr.close()

    # no orphan survives: each child dies with its parent (PR_SET_PDEATHSIG) and releases its folder lock
    deadline = time.monotonic() + 3  # PR_SET_PDEATHSIG is immediate; the watchdog polls every 0.5 s
    while time.monotonic() < deadline and any(_alive(pid) for pid in children.values()):
        time.sleep(0.05)
    assert not [pid for pid in children.values() if _alive(pid)], "a training process survived the runner"
    # the leader of a killed process reads as a zombie while its other threads (torch's, the watchdog) still exit
    # and hold its files: the lock is free once the last one has gone, a moment later
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline and not all(_lock_is_free(out / run_id) for run_id in children):
        time.sleep(0.05)
    for run_id in children:
        assert _lock_is_free(out / run_id)
        # A run seen training may still have finished in the instant before it died (the fork-server child's
        # watchdog polls every 0.5 s): its result is then complete and "ok". It is never half-written or "failed".
        result = out / run_id / "result.json"
        if result.exists():
            assert json.loads(result.read_text())["status"] == "ok"

    finished = {
        run.run_id: (out / run.run_id / "result.json").read_text()
        for run in runs
        if (out / run.run_id / "result.json").is_file()
    }
    assert 1 <= len(finished) < len(runs)

    # rerun: finished runs are not rerun, the unfinished and missing ones complete
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--quiet", "--no-report"]) == 0
    for run_id, text in finished.items():
        assert (out / run_id / "result.json").read_text() == text
    for run in runs:
        assert json.loads((out / run.run_id / "result.json").read_text())["status"] == "ok"
        episodes = sum(len(path.read_text().splitlines()) - 2 for path in (out / run.run_id / "monitor").glob("*.monitor.csv"))
        lengths = sum(
            int(float(line.split(",")[1]))
            for path in (out / run.run_id / "monitor").glob("*.monitor.csv")
            for line in path.read_text().splitlines()[2:]
        )
        assert episodes > 0 and lengths <= run.n_timesteps + 32 * 8  # the rerun started from a clean folder

    # the report counts each run once
    files = build_report(out, n_resamples=200)
    assert files.n_runs == len(runs) and files.status["ok"] == len(runs)
    assert f"{len(runs)} planned runs (each counted once): {len(runs)} ok" in files.markdown.read_text()


def test_the_recorded_command_is_what_a_user_types():
    from sb3_ppodice.experiments.layout import command_line

    assert command_line(["/x/bin/sb3-ppodice", "sweep", "run", "quick"]) == "sb3-ppodice sweep run quick"
    assert command_line(["/x/sb3_ppodice/experiments/cli.py", "sweep", "run", "a b.yml"]) == "sb3-ppodice sweep run 'a b.yml'"
    assert command_line([]) == "sb3-ppodice"


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(path): (path.stat().st_size, path.stat().st_mtime_ns) for path in folder.rglob("*") if path.is_file()}


def test_no_file_changes_after_the_runner_is_killed(tmp_path):
    """The run dies with its runner at once (the fork server's own parent-death signal), not at the watchdog's poll."""
    spec_path = write_spec(
        tmp_path, seeds=[0], n_timesteps=200_000, evaluation={"freq": 256, "n_episodes": 1}, algorithms={"ppo": {}}
    )
    (run,) = expand(load_spec(spec_path))
    out = tmp_path / "out"
    folder = out / run.run_id
    command = [
        sys.executable,
        "-m",
        "sb3_ppodice.experiments.cli",
        "sweep",
        "run",
        str(spec_path),
        "--out",
        str(out),
        "--workers",
        "1",
    ]
    runner = subprocess.Popen([*command, "--quiet", "--no-report"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not ((folder / "evaluations.npz").is_file() and (folder / "status.json").is_file()):
        time.sleep(0.05)
    assert (folder / "evaluations.npz").is_file(), "the run never started writing its evaluations"
    pid = json.loads((folder / "status.json").read_text())["pid"]
    time.sleep(1.0)  # mid-training: it evaluates and writes after every 256 steps
    assert _alive(pid)
    parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])  # the fork server
    runner.send_signal(signal.SIGKILL)
    runner.wait()
    # The kernel kills the fork server as the runner exits, and the run as the fork server exits: once both are
    # gone the run has its SIGKILL pending and runs no more code. From here on nothing may change.
    deadline = time.monotonic() + 3
    while _alive(parent) and time.monotonic() < deadline:
        time.sleep(0.001)
    assert not _alive(parent), "the fork server outlived the runner"
    before = _snapshot(folder)
    deadline = time.monotonic() + 3  # a loaded machine may need a moment to finish killing it
    while time.monotonic() < deadline and _alive(pid):
        time.sleep(0.05)
    assert not _alive(pid), "the training process outlived its runner"
    time.sleep(1.0)
    assert _snapshot(folder) == before, "a file of the run changed after its runner was killed"
    assert not (folder / "result.json").exists()


def _parent_death_signal(code: str) -> int:
    probe = "import ctypes; v = ctypes.c_int(); ctypes.CDLL(None).prctl(2, ctypes.byref(v), 0, 0, 0); print(v.value)"
    out = subprocess.run([sys.executable, "-c", f"{code}; {probe}"], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


def test_the_fork_server_dies_with_its_runner_by_signal():
    """The runs' snapshot test above waits for the fork server: this one checks the signal that kills it at once."""
    in_fork_server = "import multiprocessing.forkserver; import sb3_ppodice.experiments._preload"
    assert _parent_death_signal(in_fork_server) == signal.SIGKILL  # PR_GET_PDEATHSIG
    assert _parent_death_signal("import sb3_ppodice.experiments._preload") == 0  # elsewhere the import changes nothing
