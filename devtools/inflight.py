"""
Keep unfinished runs across sittings.

A new checkout holds only what is committed, and checkpoints are git-ignored (they are scratch for a finished run).
A sweep that must outlast a sitting therefore commits, when the sitting ends, what its unfinished runs need to
resume: the ``checkpoint.json`` and latest ``checkpoint-<timesteps>/`` of each unfinished run folder that has a
complete one (the rest of the folder is rebuilt from them), and each batched panel's ``checkpoints/*.npz``. The
next ``sweep run`` of the same spec resumes from them. A run that then finishes removes its checkpoint; commit the
removal with the finished folder (``git add -A <run folder>``).

    python -m devtools.inflight benchmarks/results          # list what would be kept, with sizes
    python -m devtools.inflight benchmarks/results --add    # git add -f it

Files over ``--max-mb`` are refused by name, and with them the whole run they belong to (an Atari checkpoint is tens
of MB, an off-policy run's replay buffer hundreds: keep those out of the history). Failed runs are not kept: a
failed run restarts (``--retry-failed``) rather than resuming.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

from sb3_ppodice.experiments.layout import CHECKPOINT_POINTER, classify, latest_checkpoint, read_json


def _files(folder: Path) -> Iterator[Path]:
    """:return: The plain files under ``folder`` (a checkpoint, or a sweep's ``checkpoints/``), sorted"""
    return (path for path in sorted(folder.rglob("*")) if path.is_file() and not path.is_symlink())


def _run_folder_files(folder: Path) -> list[Path]:
    """:return: What an unfinished run folder needs to resume (nothing when it has no complete checkpoint)"""
    pointer = read_json(folder / CHECKPOINT_POINTER) or {}
    run_id = str(pointer.get("run_id", ""))  # ``algo/env/hash/seed_N``: the folder's path below its sweep
    if not run_id or classify(folder) != "unfinished" or not folder.as_posix().endswith(run_id):
        return []
    checkpoint = latest_checkpoint(folder, run_id)
    if checkpoint is None:
        return []
    return [folder / CHECKPOINT_POINTER, *_files(checkpoint.path)]


def inflight_units(root: Path) -> dict[Path, list[Path]]:
    """
    :param root: A folder of sweeps (``benchmarks/results``) or one sweep folder
    :return: Per resumable unit (an unfinished run folder, or one batched checkpoint file), the files it needs; a
        unit is kept or left out whole (a checkpoint without its replay buffer would resume, wrongly, without it)
    """
    units: dict[Path, list[Path]] = {}
    for pointer in sorted(root.rglob(CHECKPOINT_POINTER)):
        files = _run_folder_files(pointer.parent)
        if files:
            units[pointer.parent] = files
    for folder in sorted(root.rglob("checkpoints")):
        if folder.is_dir():
            units.update({path: [path] for path in _files(folder) if not path.name.startswith(".")})
    return units


def inflight_files(root: Path) -> list[Path]:
    """:return: Every file that the unfinished runs under ``root`` need to resume, sorted"""
    return sorted(path for files in inflight_units(root).values() for path in files)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1], formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("root", type=Path, help="folder of sweeps or one sweep folder")
    parser.add_argument("--add", action="store_true", help="git add -f the files")
    parser.add_argument("--max-mb", type=float, default=5.0, help="largest file to keep, in MB (default 5)")
    args = parser.parse_args(argv)
    if not args.root.is_dir():
        parser.error(f"root={str(args.root)!r} is not a folder")
    if args.max_mb <= 0:
        parser.error(f"--max-mb={args.max_mb}: need a positive size")
    files, refused = [], 0
    for unit, unit_files in inflight_units(args.root).items():
        too_big = [path for path in unit_files if path.stat().st_size > args.max_mb * 1e6]
        for path in too_big:
            print(f"refused: {path} is {path.stat().st_size / 1e6:.1f} MB (over --max-mb={args.max_mb}),", file=sys.stderr)
        if too_big:
            print(f"  so nothing of {unit} is kept (it would resume without that file)", file=sys.stderr)
            refused += 1
        else:
            files.extend(unit_files)
    total = sum(path.stat().st_size for path in files)
    for path in files:
        print(path)
    print(f"{len(files)} files, {total / 1e6:.1f} MB", file=sys.stderr)
    if args.add and files:
        subprocess.run(["git", "add", "-f", "--", *map(str, files)], check=True)
    return 1 if refused else 0


if __name__ == "__main__":
    sys.exit(main())
