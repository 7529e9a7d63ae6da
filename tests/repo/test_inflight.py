"""``devtools.inflight``: what a stopped sweep needs to resume in a new checkout, and nothing else."""

import json
import zipfile
from pathlib import Path

import pytest

from devtools.inflight import inflight_files, main


def _run_folder(sweep: Path, run_id: str, finished: bool = False, pointer_id: str | None = None) -> Path:
    folder = sweep / run_id
    checkpoint = folder / "checkpoint-2048"
    (checkpoint / "files").mkdir(parents=True)
    with zipfile.ZipFile(checkpoint / "model.zip", "w") as archive:  # what latest_checkpoint accepts as complete
        archive.writestr("data", "{}")
        archive.writestr("policy.pth", b"\0")
    (checkpoint / "state.pkl").write_bytes(b"state")
    (checkpoint / "files" / "progress.csv").write_text("a\n1\n")
    pointer = {"dir": checkpoint.name, "run_id": pointer_id or run_id, "timesteps": 2048, "segment": 0, "seconds": 1.0}
    (folder / "checkpoint.json").write_text(json.dumps(pointer))
    (folder / "run.json").write_text("{}")
    (folder / "progress.csv").write_text("a\n1\n")
    (folder / ".lock").write_text("")
    (folder / "progress.json").write_text("{}")
    if finished:
        (folder / "result.json").write_text(json.dumps({"status": "ok"}))
    return folder


def test_keeps_unfinished_runs_with_a_checkpoint_and_batched_panels(tmp_path: Path) -> None:
    sweep = tmp_path / "results" / "sweep"
    running = _run_folder(sweep, "ppo/Hopper-v5/abc/seed_1")
    _run_folder(sweep, "ppo/Hopper-v5/abc/seed_0", finished=True)  # finished: its folder is committed as it is
    _run_folder(sweep, "ppo/Hopper-v5/abc/seed_2", pointer_id="ppo/Hopper-v5/abc/seed_9")  # another run's pointer
    panels = tmp_path / "results" / "study" / "checkpoints"
    panels.mkdir(parents=True)
    (panels / "reinforce-softmax-linear-sgd.npz").write_bytes(b"npz")
    (panels / ".reinforce-softmax-linear-sgd.npz.tmp-1").write_bytes(b"half")

    files = {path.relative_to(tmp_path).as_posix() for path in inflight_files(tmp_path / "results")}
    run = running.relative_to(tmp_path).as_posix()
    assert files == {
        f"{run}/checkpoint.json",
        f"{run}/checkpoint-2048/model.zip",
        f"{run}/checkpoint-2048/state.pkl",
        f"{run}/checkpoint-2048/files/progress.csv",
        "results/study/checkpoints/reinforce-softmax-linear-sgd.npz",
    }


def test_a_refused_file_leaves_its_whole_run_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    big = _run_folder(tmp_path, "td3/Hopper-v5/abc/seed_1")
    (big / "checkpoint-2048" / "replay_buffer.pkl").write_bytes(b"x" * 20_000)
    small = _run_folder(tmp_path, "td3/Hopper-v5/abc/seed_2")
    assert main([str(tmp_path), "--max-mb", "0.01"]) == 1
    out, err = capsys.readouterr()
    assert "replay_buffer.pkl is 0.0 MB (over --max-mb=0.01)" in err and f"nothing of {big} is kept" in err
    assert str(big) not in out and f"{small}/checkpoint.json" in out and f"{small}/checkpoint-2048/state.pkl" in out
    assert main([str(tmp_path)]) == 0


def test_shard_checkpoints_are_kept(tmp_path: Path) -> None:
    panels = tmp_path / "study" / "checkpoints"
    panels.mkdir(parents=True)
    names = ["ppo-softmax-linear-adam.shard-1-of-2.npz", "ppo-softmax-linear-adam.shard-2-of-2.done.npz"]
    for name in names:
        (panels / name).write_bytes(b"npz")
    assert [path.name for path in inflight_files(tmp_path)] == names
