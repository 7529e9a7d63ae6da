"""``kind: stepsize_batched`` through the CLI: validation before any work, dry run, resumable panels, report."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from sb3_ppodice.experiments.cli import main
from sb3_ppodice.experiments.spec import SpecError
from sb3_ppodice.stepsize.batched.report import optimum_table
from sb3_ppodice.stepsize.batched.spec import load_batched_spec, log_uniform, parse_batched_spec
from sb3_ppodice.stepsize.batched.store import curve_iterations, load_panels

SPEC = {
    "name": "tiny",
    "kind": "stepsize_batched",
    "study": {
        "policies": ["softmax"],
        "approximators": ["linear", "mlp"],
        "optimizers": ["adam"],
        "step_sizes": {"low": 1e-3, "high": 10.0, "n": 6},
        "n_episodes": 4,
        "max_iterations": 3,
    },
}


def _write(tmp_path: Path, spec: dict, name: str = "spec.yml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.mark.parametrize(
    "change, key, fragment",
    [
        ({"step_sizes": {"low": 1.0, "high": 0.1, "n": 3}}, "study.step_sizes", "need low < high"),
        ({"step_sizes": {"low": "1.0e2", "high": 10.0, "n": 3}}, "study.step_sizes.low", "YAML 1.1 reads 1.0e2"),
        ({"optimizers": ["adamw"]}, "study.optimizers[0]", "did you mean 'adam'"),
        ({"n_episodes": 1}, "study.n_episodes", "integer >= 2"),
        ({"max_iteration": 5}, "study.max_iteration", "did you mean 'max_iterations'"),
        ({"baseline": "yes"}, "study.baseline", "true or false"),
        ({"step_sizes": {"low": 1.0e-3, "high": 1.0}}, "study.step_sizes.n", "missing"),
        ({"seed": 1.5}, "study.seed", "1.5 is not a non-negative integer"),
        ({"policies": []}, "study.policies", "expected a non-empty list"),
        ({"policies": ["softmax", "softmax"]}, "study.policies", "duplicates"),
        ({"algorithms": ["ppodice"], "policies": ["squashed_gaussian"]}, "study.policies", "[softmax] only"),
        ({"algorithms": ["ppodice"], "dice": {"gamma": 1.0}}, "study.dice.gamma", "1.0"),
        ({"algorithms": ["ppodice"], "dice": {"dice_lambda": "adaptive"}}, "study.dice.dice_lambda", "adaptive"),
        ({"algorithms": ["ppodice"], "dice": {"target_divergence": 0}}, "study.dice.target_divergence", "0"),
        ({"algorithms": ["ppodice"], "dice": {"n_disc_step": 2}}, "study.dice.n_disc_step", "did you mean 'n_disc_steps'"),
        (
            {"algorithms": ["ppodice"], "dice": {"divergence_estimator": "chained"}},
            "study.dice.divergence_estimator",
            "'chained'",
        ),
    ],
)
def test_bad_spec_exits_2_before_writing_anything(tmp_path, capsys, change, key, fragment):
    spec = json.loads(json.dumps(SPEC))
    spec["study"].update(change)
    out = tmp_path / "out"
    for extra in (["--dry-run"], []):
        assert main(["sweep", "run", str(_write(tmp_path, spec)), "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err
        assert f"key {key!r}" in err and fragment in err
        assert not out.exists()


def test_bad_top_level_names_the_key():
    with pytest.raises(SpecError, match="key 'name': 'a/b': expected the sweep's name"):
        parse_batched_spec({**SPEC, "name": "a/b"})
    with pytest.raises(SpecError, match="key 'extra': unknown key"):
        parse_batched_spec({**SPEC, "extra": 1})


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", "run", str(_write(tmp_path, SPEC)), "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "2 panels x 6 agents = 12 agents" in text and "reinforce-softmax-mlp-adam" in text and "finished: 0 of 2" in text
    assert not out.exists()


def test_run_resume_rerun_on_change_and_report(tmp_path, capsys):
    out = tmp_path / "out"
    spec_path = _write(tmp_path, SPEC)
    assert main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2"]) == 0
    agents, curves, panels = load_panels(out)
    assert sorted(panels["panel"]) == ["reinforce-softmax-linear-adam", "reinforce-softmax-mlp-adam"]
    assert len(agents) == 12 and set(curves["iteration"]) <= {1, 2, 3}
    assert (out / "report.md").is_file() and (out / "report.html").is_file() and (out / "figures" / "iterations.png").is_file()
    spec = load_batched_spec(spec_path)
    assert np.array_equal(agents.loc[agents["panel"] == panels["panel"][0], "step_size"], spec.step_sizes)
    stamp = {p: (out / "panels" / p / "panel.json").stat().st_mtime_ns for p in panels["panel"]}
    capsys.readouterr()
    # resume: nothing to do; a half-written panel from an interrupted run is ignored
    (out / "panels" / ".reinforce-softmax-mlp-adam.tmp-1").mkdir()
    assert main(["sweep", "run", str(spec_path), "--out", str(out), "--no-report"]) == 0
    assert "2 panels finished before, 0 to run" in capsys.readouterr().out
    assert stamp == {p: (out / "panels" / p / "panel.json").stat().st_mtime_ns for p in panels["panel"]}
    # the dry run of a larger grid estimates its new panels from the finished ones of the same kind
    larger = json.loads(json.dumps(SPEC))
    larger["study"]["optimizers"] = ["adam", "sgd"]
    assert main(["sweep", "run", str(_write(tmp_path, larger, "larger.yml")), "--out", str(out), "--dry-run"]) == 0
    walls = sorted(float(panels.loc[panels["panel"] == p, "wall_s"].iloc[0]) for p in panels["panel"])
    text = capsys.readouterr().out
    assert "finished: 2 of 4 panels" in text and "for 2 of the 2 panels left" in text
    assert f"about {sum(walls):.0f} s of one worker's time" in text
    # a changed setting reruns the panels it changes
    changed = json.loads(json.dumps(SPEC))
    changed["study"]["threshold"] = 4.0
    assert main(["sweep", "run", str(_write(tmp_path, changed, "changed.yml")), "--out", str(out), "--no-report"]) == 0
    assert "0 panels finished before, 2 to run" in capsys.readouterr().out
    # sweep report dispatches on the folder's kind
    (out / "report.md").unlink()
    assert main(["sweep", "report", str(out)]) == 0
    assert "The optimum per panel" in (text := (out / "report.md").read_text()) and "agents. REINFORCE, " in text
    # a grid still running (linear-adam and mlp-sgd, not linear-sgd or mlp-adam): the empty cells are left blank
    (out / "panels" / "reinforce-softmax-mlp-adam").rename(out / "panels" / "reinforce-softmax-mlp-sgd")
    assert main(["sweep", "report", str(out)]) == 0
    assert (out / "figures" / "iterations.png").is_file() and "mlp-sgd" in (out / "report.md").read_text()


def test_log_uniform_draws_keep_their_prefix_and_range():
    short, long = log_uniform(1e-8, 1e4, 10, 3), log_uniform(1e-8, 1e4, 800, 3)
    assert long[:10] == short
    assert min(long) >= 1e-8 and max(long) <= 1e4
    logs = np.log10(long)
    assert abs(np.mean(logs) - (-2.0)) < 0.5 and np.std(logs) > 3  # spread over the 12 decades


def test_curve_iterations_are_log_spaced_with_both_ends():
    points = curve_iterations(2000)
    assert points[0] == 1 and points[-1] == 2000 and 80 <= len(points) <= 120
    assert np.all(np.diff(points) > 0)


def test_optimum_table_by_hand():
    # 20 agents, windows of 5: successes fast around agents 10-14, slow below, none above (a cliff)
    step_sizes = np.geomspace(1e-4, 1e1, 20)
    success = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)
    iterations = np.array([50] * 5 + [30, 30, 30, 30, 30] + [5, 4, 3, 4, 5] + [50] * 5)
    agents = pd.DataFrame(
        {
            "panel": "p",
            "agent": np.arange(20),
            "step_size": step_sizes,
            "success": success,
            "diverged": np.arange(20) >= 18,
            "iterations": iterations,
            "frozen_at": np.where(np.arange(20) == 16, 7, 0),
        }
    )
    row = optimum_table(agents).iloc[0]
    assert row["optimal_median_iterations"] == 4
    assert row["optimal_step_size"] == pytest.approx(step_sizes[12])
    assert (row["success_at_optimum"], row["success_below"], row["success_above"]) == (1.0, 1.0, 0.0)
    assert (row["diverged"], row["frozen"], row["agents"]) == (2, 1, 20)
    # windows starting at 11, 12 keep 4 / 5 and 3 / 5 successes; the one starting at 13 has 2 / 5 < 1 / 2: the cliff
    assert row["cliff_step_size"] == pytest.approx(step_sizes[15]) and row["success_past_cliff"] == pytest.approx(0.4)


def test_figure_titles_name_the_algorithm_when_a_folder_holds_two():
    import matplotlib.pyplot as plt

    from sb3_ppodice.stepsize.batched.report import _grid

    for panels, titles in (
        (["ppo-softmax-mlp-sgd", "reinforce-softmax-mlp-sgd"], ["ppo-softmax-mlp / sgd", "reinforce-softmax-mlp / sgd"]),
        (["reinforce-softmax-mlp-sgd", "reinforce-softmax-linear-sgd"], ["softmax-linear / sgd", "softmax-mlp / sgd"]),
    ):
        fig, axes = _grid(panels)
        assert sorted(ax.get_title() for ax in axes.values()) == titles
        plt.close(fig)


def test_ppodice_panels_run_report_and_hash_their_settings(tmp_path):
    """PPO and PPODICE panels side by side through the CLI: PPODICE's curves reach the stored tables, its settings
    reach its hash only (the PPO panel keeps its hash), and lambda 0 gives PPO's numbers."""
    spec = json.loads(json.dumps(SPEC))
    spec["study"].update(algorithms=["ppo", "ppodice"], approximators=["mlp"], max_iterations=2)
    out = tmp_path / "out"
    assert main(["sweep", "run", str(_write(tmp_path, spec)), "--out", str(out), "--workers", "1"]) == 0
    agents, curves, panels = load_panels(out)
    assert sorted(panels["panel"]) == ["ppo-softmax-mlp-adam", "ppodice-softmax-mlp-adam"]
    dice = curves[curves["panel"] == "ppodice-softmax-mlp-adam"]
    assert {"divergence", "dice_lambda", "divergence_heldout", "disc_active_fraction"} <= set(curves.columns)
    first = dice[dice["iteration"] == 1]
    assert np.isfinite(first["divergence"]).all() and (first["dice_lambda"] == 0.1).all()  # the target mode's start
    report = (out / "report.md").read_text()
    assert "The optimum per panel" in report and "agents. PPO and PPODICE, 4 episodes per iteration" in report
    base = load_batched_spec(_write(tmp_path, spec, "a.yml"))
    spec["study"]["dice"] = {"target_divergence": 0.02}
    other = load_batched_spec(_write(tmp_path, spec, "b.yml"))
    ppo, ppodice = base.panels
    assert base.panel_hash(ppo) == other.panel_hash(ppo) and base.panel_hash(ppodice) != other.panel_hash(ppodice)
    # a fixed lambda of 0 is PPO, agent for agent
    spec["study"].update(algorithms=["ppodice"], dice={"dice_lambda": 0.0})
    zero = tmp_path / "zero"
    assert main(["sweep", "run", str(_write(tmp_path, spec, "c.yml")), "--out", str(zero), "--no-report"]) == 0
    zero_agents = load_panels(zero)[0]
    ppo_agents = agents[agents["panel"] == "ppo-softmax-mlp-adam"].reset_index(drop=True)
    for column in ("success", "iterations", "final_return", "final_entropy"):
        assert np.array_equal(zero_agents[column].to_numpy(), ppo_agents[column].to_numpy(), equal_nan=True), column


def test_chain_rule_panels_run_and_hash_the_estimator_only_when_it_is_the_chain_rule(tmp_path):
    """``dice.divergence_estimator: chain`` runs PPODICE's chain rule on the engine (its estimate reaches the curves);
    it enters the PPODICE panel's hash, while the joint estimate, written out or left to its default, keeps the hash
    the panel had before the key existed."""
    spec = json.loads(json.dumps(SPEC))
    spec["study"].update(algorithms=["ppodice"], approximators=["mlp"], max_iterations=2)
    spec["study"]["dice"] = {"divergence_estimator": "chain"}
    out = tmp_path / "out"
    assert main(["sweep", "run", str(_write(tmp_path, spec)), "--out", str(out), "--workers", "1"]) == 0
    assert "agents. PPODICE (the chain-rule estimate), 4 episodes per iteration" in (out / "report.md").read_text()
    curves = load_panels(out)[1]
    first = curves[curves["iteration"] == 1]  # the update after the first iteration (the last one has none)
    assert np.isfinite(first["divergence"]).all() and np.isfinite(first["divergence_heldout"]).all()
    assert (first["divergence"] > 0).any()
    chain = load_batched_spec(_write(tmp_path, spec, "chain.yml"))
    spec["study"]["dice"] = {"divergence_estimator": "joint"}
    joint = load_batched_spec(_write(tmp_path, spec, "joint.yml"))
    spec["study"]["dice"] = {}
    default = load_batched_spec(_write(tmp_path, spec, "default.yml"))
    (panel,) = default.panels
    assert joint.panel_hash(panel) == default.panel_hash(panel) != chain.panel_hash(panel)
