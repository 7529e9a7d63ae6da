"""A run that raises or crashes is marked failed with its error, the others complete, the exit code is non-zero;
failed runs are kept unless --retry-failed."""

import json

from experiments_helpers import child_env, write_spec

from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.spec import expand, load_spec


def test_failing_and_crashing_runs(tmp_path, monkeypatch, capsys):
    child_env(monkeypatch)
    algorithms = {
        "ppo": {},
        "ppodice": {"grid": {"lambda_quantile": [0.9, 7.0]}},  # 7.0 passes the type check, PPODICE rejects it
        "crasher": {"class": "experiments_helpers.CrashingPPO"},  # dies by SIGKILL
    }
    spec_path = write_spec(tmp_path, seeds=[0], n_timesteps=512, algorithms=algorithms)
    out = tmp_path / "out"
    argv = ["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--quiet", "--no-report"]
    assert cli.main(argv) == 1
    results = {run.run_id: json.loads((out / run.run_id / "result.json").read_text()) for run in expand(load_spec(spec_path))}
    status = {run_id: result["status"] for run_id, result in results.items()}
    assert sorted(status.values()) == ["failed", "failed", "ok", "ok"]
    bad = next(result for run_id, result in results.items() if run_id.startswith("ppodice") and result["status"] == "failed")
    assert "ValueError" in bad["error"] and "lambda_quantile" in bad["error"] and "Traceback" in bad["error_tail"]
    crashed = next(result for run_id, result in results.items() if run_id.startswith("crasher"))
    assert crashed["status"] == "failed" and "SIGKILL" in crashed["error"]
    printed = capsys.readouterr().out
    assert printed.count("FAILED") == 2

    # rerun without --retry-failed: failed runs are kept (not rerun), still non-zero
    before = {run_id: (out / run_id / "result.json").read_text() for run_id in results}
    assert cli.main(argv) == 1
    assert "2 already finished (skipped), 2 failed before (kept; rerun them with --retry-failed)" in capsys.readouterr().out
    assert before == {run_id: (out / run_id / "result.json").read_text() for run_id in results}

    # --retry-failed reruns exactly the failed ones
    assert cli.main([*argv, "--retry-failed"]) == 1
    assert "0 ok, 2 failed, 2 already finished (skipped)" in capsys.readouterr().out
    for run_id, result in results.items():
        after = (out / run_id / "result.json").read_text()
        assert (after == before[run_id]) == (result["status"] == "ok")
