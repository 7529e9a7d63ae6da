"""A tiny sweep through the Ray executor on a local Ray instance: same run function, same folder layout,
with a shared filesystem and with run folders returned to the driver."""

import json

import pytest
from experiments_helpers import write_spec
from extras import import_extra

from sb3_ppodice.experiments.plan import expand, load_spec
from sb3_ppodice.experiments.report import build_report

ray = import_extra("ray", "ray")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _check_folder(folder):
    result = json.loads((folder / "result.json").read_text())
    assert result["status"] == "ok", result
    for name in ("run.json", "config.yml", "versions.json", "evaluations.npz", "model.zip", "stdout.txt"):
        assert (folder / name).is_file(), name
    assert list((folder / "monitor").glob("*.monitor.csv"))


def test_tiny_ray_sweep(tmp_path, local_ray):
    from sb3_ppodice.experiments.ray_executor import run_sweep_ray

    spec_path = write_spec(tmp_path, seeds=[0, 1], n_timesteps=1024, algorithms={"ppo": {}})
    runs = expand(load_spec(spec_path))
    plan = {"spec_text": spec_path.read_text(), "command": "test", "settings": {"name": "tiny"}}
    out = tmp_path / "shared"
    outcome = run_sweep_ray(runs, out, workers=2, progress=False, plan=plan)
    assert outcome.exit_code == 0 and sorted(outcome.ok) == sorted(run.run_id for run in runs)
    for run in runs:
        _check_folder(out / run.run_id)
    files = build_report(out, n_resamples=100)
    assert files.n_runs == 2 and files.status["ok"] == 2

    again = run_sweep_ray(runs, out, workers=2, progress=False, plan=plan)  # resumable like the local runner
    assert again.exit_code == 0 and not again.ok and sorted(again.skipped) == sorted(run.run_id for run in runs)

    returned = tmp_path / "returned"  # no shared filesystem: the worker sends the folder back
    outcome = run_sweep_ray(runs[:1], returned, progress=False, return_files=True, plan=plan)
    assert outcome.exit_code == 0
    _check_folder(returned / runs[0].run_id)
    assert not (returned / runs[0].run_id / ".result.json.tmp").exists()


def test_ray_order_seed(tmp_path, local_ray):
    """``--order seed`` holds for Ray too: with one run in flight, every algorithm's seed 0 starts before any seed 1."""
    from sb3_ppodice.experiments.ray_executor import run_sweep_ray

    spec_path = write_spec(tmp_path, n_timesteps=256, evaluation={"freq": 256, "n_episodes": 1})
    runs = expand(load_spec(spec_path))  # plan order: ppo s0, ppo s1, ppodice s0, ppodice s1
    out = tmp_path / "out"
    outcome = run_sweep_ray(runs, out, workers=1, progress=False, seed_first=True)
    assert outcome.exit_code == 0
    started = sorted(runs, key=lambda run: json.loads((out / run.run_id / "status.json").read_text())["start"])
    assert [(run.algo, run.seed) for run in started] == [("ppodice", 0), ("ppo", 0), ("ppodice", 1), ("ppo", 1)]
