"""
The ``sb3-ppodice`` command line. Only this module touches argv and chooses folders.

``sb3-ppodice sweep run SPEC [--workers N] [--executor local|ray] [--address ADDR] [--out DIR] [--dry-run]
[--retry-failed] [--set [ALGO.]KEY=VALUE ...]`` and ``sb3-ppodice sweep report DIR``; also runnable as
``python -m sb3_ppodice.experiments.cli ...``. Subcommands register through ``add_*_commands(subparsers)``
functions, so later commands (e.g. ``evaluate``) plug into :func:`build_parser` the same way.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from sb3_ppodice.experiments.arguments import non_negative_int, positive_float, positive_int
from sb3_ppodice.experiments.evaluate import add_evaluate_command

try:
    from sb3_ppodice.experiments import kinds, layout
except ImportError as _error:  # the harness's packages are the `experiments` extra
    _HARNESS_MISSING: ImportError | None = _error
else:
    _HARNESS_MISSING = None

__all__ = ["COMMANDS", "add_sweep_commands", "build_parser", "main"]

EXIT_USAGE = 2


def _spec_kind(path: str) -> Any:
    """The ``kind`` of a spec file, or None (unreadable files are left to the harness's own error messages)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return None
    return data.get("kind") if isinstance(data, dict) else None


#: The sweep specs shipped with the package (``sb3-ppodice sweep run quick`` runs ``sweeps/quick.yml``)
SHIPPED_SPECS = Path(__file__).resolve().parents[1] / "sweeps"


def shipped_specs() -> list[str]:
    """:return: The names of the shipped sweep specs"""
    return sorted(path.stem for path in SHIPPED_SPECS.glob("*.yml"))


def _resolve_spec(text: str) -> str | None:
    """A spec file, or the name of a shipped spec; None (after saying why) when neither."""
    if Path(text).exists() or not re.fullmatch(r"[A-Za-z0-9_-]+", text):
        return text
    shipped = SHIPPED_SPECS / f"{text}.yml"
    if shipped.is_file():
        print(f"using the shipped spec {shipped}", file=sys.stderr)
        return str(shipped)
    print(f"error: {text!r} is neither a spec file nor a shipped spec; shipped: {shipped_specs()}", file=sys.stderr)
    return None


def _only_algorithms(runs: list[Any], only: list[str] | None, names: list[str]) -> list[Any]:
    """
    The runs of the algorithms named by ``--only`` (all runs when it is not given).

    :raises SpecError: When a name is not one of the spec's algorithms (named, with those allowed)
    """
    from sb3_ppodice.experiments.spec import only_algorithms

    if not only:
        return runs
    wanted = only_algorithms(only, names)
    return [run for run in runs if run.algo in wanted]


def _sweep_run(args: argparse.Namespace) -> int:
    spec_path = _resolve_spec(args.spec)
    if spec_path is None:
        return EXIT_USAGE
    args.spec = spec_path
    engine = kinds.engine(_spec_kind(args.spec))
    if engine is not None:  # it reads --only itself (args.only)
        return int(engine.run_command(args))
    from sb3_ppodice.experiments import runner
    from sb3_ppodice.experiments.plan import expand, load_spec, parse_overrides, plan_summary
    from sb3_ppodice.experiments.spec import SpecError

    try:
        spec = load_spec(args.spec)
        planned = expand(spec, parse_overrides(args.set or [], spec))
        runs = _only_algorithms(planned, args.only, list(spec.algorithms))
    except SpecError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    out_dir = Path(args.out) if args.out else Path("runs") / spec.name
    workers = args.workers or os.cpu_count() or 1
    if args.dry_run:
        finished, kept_failed, left = runner.resume_split(runs, out_dir, args.retry_failed)
        measured = runner.measured_wall_times(runs, out_dir) if finished and left else {}
        resumed: dict[str, int] = {}  # an interrupted run of a spec with checkpoint_freq goes on from its latest checkpoint
        for run in left:
            kept = layout.latest_checkpoint(out_dir / run.run_id, run.run_id) if run.checkpoint_freq else None
            if kept is not None:
                resumed[run.run_id] = kept.timesteps
        print(
            plan_summary(spec, runs, workers, len(finished), len(kept_failed), left=left, measured=measured, resumed=resumed)
        )
        for run in left:
            if run.run_id in resumed:
                at = f"{resumed[run.run_id]:,} of {run.n_timesteps:,}"
                print(f"  {run.run_id}: resumes from its checkpoint at {at} timesteps")
        print(f"  output folder: {out_dir} (nothing was written: dry run)")
        return 0
    try:
        layout.check_out_dir(out_dir)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    command = layout.command_line()
    settings = {
        key: value
        for key, value in spec.to_dict().items()
        if key in ("name", "thresholds", "comparisons", "bootstrap", "envs", "seeds", "kind", "study", "reference")
    }
    plan = {"spec_text": Path(args.spec).read_text(), "command": command, "settings": settings, "planned": planned}
    print(plan_summary(spec, runs, workers), file=sys.stderr)
    try:
        if args.executor == "ray":
            from sb3_ppodice.experiments.ray_executor import run_sweep_ray

            outcome = run_sweep_ray(
                runs,
                out_dir,
                address=args.address,
                workers=args.workers,
                retry_failed=args.retry_failed,
                num_cpus=args.cpus_per_run,
                max_retries=args.max_retries,
                return_files=args.return_files,
                progress=not args.quiet,
                command_line=command,
                plan=plan,
                seed_first=args.order == "seed",
            )
        else:
            outcome = runner.run_sweep(
                runs,
                out_dir,
                workers,
                args.retry_failed,
                progress=not args.quiet,
                command_line=command,
                plan=plan,
                seed_first=args.order == "seed",
            )
    except (layout.SweepBusy, RuntimeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    print(
        f"sweep {spec.name!r} in {out_dir}: {len(outcome.ok)} ok, {len(outcome.failed)} failed, "
        f"{len(outcome.skipped)} already finished (skipped), {len(outcome.kept_failed)} failed before (kept"
        f"{'; rerun them with --retry-failed' if outcome.kept_failed else ''})"
        + (" -- interrupted: unfinished runs rerun next time" if outcome.interrupted else "")
    )
    for run_id in outcome.failed + outcome.kept_failed:
        result = layout.read_json(out_dir / run_id / layout.RESULT_NAME) or {}
        print(f"  FAILED {run_id}: {result.get('error')}")
    if not args.no_report and not outcome.interrupted:
        from sb3_ppodice.experiments.report import build_report

        files = build_report(out_dir)
        print(f"report: {files.markdown} and {files.html}")
    return outcome.exit_code


def _sweep_report(args: argparse.Namespace) -> int:
    from sb3_ppodice.experiments.layout import read_json
    from sb3_ppodice.experiments.report import build_report

    folder = Path(args.dir)
    engine = kinds.engine(((read_json(folder / "plan.json") or {}).get("sweep") or {}).get("kind"))
    if engine is not None:
        return int(engine.report_command(folder))
    try:
        files = build_report(folder, n_resamples=args.n_resamples)
    except (FileNotFoundError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    print(f"{files.n_runs} runs ({', '.join(f'{k} {v}' for k, v in files.status.items())}): {files.markdown}, {files.html}")
    if files.status.get("damaged"):
        print(f"warning: {files.status['damaged']} damaged run(s), listed in the report and left out of it", file=sys.stderr)
        return 1 if args.strict else 0
    return 0


def add_sweep_commands(subparsers: Any) -> None:
    """
    Register ``sweep run``, ``sweep report`` and ``sweep schema``.

    :param subparsers: The top-level parser's subparsers
    """
    sweep = subparsers.add_parser("sweep", help="run and report comparison sweeps", description="Comparison sweeps.")
    commands = sweep.add_subparsers(dest="sweep_command", required=True, metavar="{run,report,schema}")

    run = commands.add_parser(
        "run", help="run a sweep spec (resumable)", description="Run a sweep: finished runs are skipped."
    )
    run.add_argument("spec", help="sweep spec YAML file, or the name of a shipped spec (quick, mujoco_v5, stepsize_seed, ...)")
    run.add_argument("--workers", type=positive_int, default=None, help="concurrent runs (default: number of cores)")
    run.add_argument("--executor", choices=("local", "ray"), default="local", help="local subprocesses or Ray tasks")
    run.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else a local Ray)")
    run.add_argument("--cpus-per-run", type=positive_float, default=1.0, help="Ray: CPUs reserved per run (> 0)")
    run.add_argument("--max-retries", type=non_negative_int, default=3, help="Ray: retries of a task whose worker died (>= 0)")
    run.add_argument("--return-files", action="store_true", help="Ray: send run folders back (no shared filesystem)")
    run.add_argument("--out", default=None, help="sweep folder (default: runs/<spec name>)")
    run.add_argument("--dry-run", action="store_true", help="print the plan, its cost and the reachable p-values; run nothing")
    run.add_argument("--retry-failed", action="store_true", help="rerun runs that failed before (default: keep them, exit 1)")
    run.add_argument(
        "--set", action="append", metavar="[ALGO.]KEY=VALUE", help="override a hyperparameter (highest precedence)"
    )
    run.add_argument(
        "--order",
        choices=("cost", "seed"),
        default="cost",
        help="run order: longest first, or seed first (every algorithm and env gets a seed before the next one)",
    )
    run.add_argument(
        "--only",
        action="append",
        metavar="ALGO[,ALGO]",
        help="run only these algorithms of the spec (repeatable; the others are left for a later call)",
    )
    run.add_argument("--no-report", action="store_true", help="do not build the report at the end")
    run.add_argument("--quiet", action="store_true", help="no live progress display")
    run.set_defaults(handler=_sweep_run)

    report = commands.add_parser("report", help="collect a sweep folder and write report.md / report.html")
    report.add_argument("dir", help="sweep folder")
    report.add_argument("--n-resamples", type=positive_int, default=None, help="bootstrap resamples (default: the spec's)")
    report.add_argument(
        "--strict", action="store_true", help="exit 1 when a run's files are damaged (default: report, exit 0)"
    )
    report.set_defaults(handler=_sweep_report)

    schema = commands.add_parser("schema", help="print the keys of a sweep spec, from the spec's typed models")
    schema.add_argument("--json", action="store_true", help="print the JSON schema instead of the table")
    schema.add_argument(
        "--kind", choices=["sweep", *kinds.study_kinds(), *kinds.engine_kinds()], default="sweep", help="the spec's kind"
    )
    schema.set_defaults(handler=_sweep_schema)


def _sweep_schema(args: argparse.Namespace) -> int:
    import json

    from sb3_ppodice.experiments.spec import SweepFile
    from sb3_ppodice.experiments.spec_checks import schema_rows

    engine, study = kinds.engine(args.kind), kinds.study(args.kind)
    model = engine.SCHEMA if engine is not None else SweepFile
    if args.json:
        schema = model.model_json_schema(by_alias=True)
        if study is not None:  # the study block's own definitions join the file's, so that every $ref resolves
            block = study.SCHEMA.model_json_schema(by_alias=True)
            definitions = {**schema.get("$defs", {}), **block.pop("$defs", {})}
            schema = {**schema, "properties": {**schema["properties"], "study": block}, "$defs": definitions}
        print(json.dumps(schema, indent=2))
        return 0
    rows = schema_rows(model) + (schema_rows(study.SCHEMA, "study.") if study is not None else [])
    rows = [("key", "expected", "default", "description"), *rows]
    widths = [max(len(row[column]) for row in rows) for column in range(3)]
    for row in rows:
        print("  ".join(cell.ljust(width) for cell, width in zip(row[:3], widths)) + "  " + row[3])
    return 0


#: Registration functions of the top-level commands; a new command adds its own here.
COMMANDS: list[Callable[[Any], None]] = [add_sweep_commands, add_evaluate_command]


def build_parser() -> argparse.ArgumentParser:
    """:return: The ``sb3-ppodice`` parser with every registered command"""
    parser = argparse.ArgumentParser(prog="sb3-ppodice", description="sb3-ppodice command line")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in COMMANDS:
        register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """
    :param argv: Arguments (default: ``sys.argv[1:]``)
    :return: Exit code: 0 ok, 1 a run failed, 2 bad input, 130 interrupted
    """
    if _HARNESS_MISSING is not None:
        missing = _HARNESS_MISSING.name or str(_HARNESS_MISSING)
        print(
            f"sb3-ppodice: the command line needs the experiments extra ({missing} is not installed): "
            "pip install 'sb3-ppodice[experiments]'",
            file=sys.stderr,
        )
        return EXIT_USAGE
    args = build_parser().parse_args(argv)
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
