"""The step-size study sweep kind: log-uniform draws, expansion, validation, outcomes, and a tiny study end to end."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from sb3_ppodice.experiments import cli
from sb3_ppodice.experiments.plan import expand, load_spec, parse_spec
from sb3_ppodice.experiments.spec import RunSpec, SpecError
from sb3_ppodice.experiments.train import train_one
from sb3_ppodice.stepsize import study

PNG = b"\x89PNG\r\n\x1a\n"
SWEEPS = Path(__file__).resolve().parents[2] / "sweeps"
# Tiny on-policy settings: PPO updates every 32 steps, REINFORCE every episode (<= 200 steps)
TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}


def study_spec(**changes):
    spec = {
        "name": "tiny_study",
        "kind": "stepsize_study",
        "n_timesteps": 2000,
        "seeds": [0],
        "evaluation": {"freq": 64, "n_episodes": 1},
        "algorithms": {"ppo": {"hyperparams": TINY_PPO}, "reinforce": {"hyperparams": {"n_episodes": 1}}},
        "study": {
            "step_sizes": {"low": 1.0e-4, "high": 1.0e-2, "n": 2},
            "seed": 3,
            "optimizers": ["adam"],
            "parameterisations": ["softmax"],
            "threshold": 100.0,  # unreachable (the far goal pays 10): every run is censored at the cap
            "n_episodes": 2,
            "max_iterations": 2,
        },
    }
    for key, value in changes.items():
        if key.startswith("study."):
            spec["study"][key[6:]] = value
        else:
            spec[key] = value
    return spec


# --------------------------------------------------------------------------------------------------------------------
# Draws and expansion


def test_log_uniform_draws_are_deterministic_and_in_range():
    first = study.log_uniform_step_sizes(1e-5, 1e-1, 8, seed=0)
    assert first == study.log_uniform_step_sizes(1e-5, 1e-1, 8, seed=0)
    assert first != study.log_uniform_step_sizes(1e-5, 1e-1, 8, seed=1)
    assert len(first) == 8 and first == sorted(first) and all(1e-5 <= value <= 1e-1 for value in first)
    # the hand computation: exp(log low + u (log high - log low)), u ~ U(0, 1) from default_rng(seed), 4 digits
    u = np.sort(np.random.default_rng(0).uniform(size=8))
    expected = np.exp(np.log(1e-5) + u * (np.log(1e-1) - np.log(1e-5)))
    np.testing.assert_allclose(first, expected, rtol=5e-4)
    # log-uniform: half of the draws below the geometric midpoint, each decade about equally filled
    many = np.array(study.log_uniform_step_sizes(1e-4, 1.0, 4000, seed=7))
    assert abs(np.mean(many < 1e-2) - 0.5) < 0.03
    counts = np.histogram(np.log10(many), bins=4, range=(-4, 0))[0]
    assert counts.min() > 0.9 * 1000 and counts.max() < 1.1 * 1000


def test_expansion_counts_and_resolved_hyperparams():
    spec = study_spec(
        seeds=[0, 1],
        algorithms={"ppo": {"hyperparams": TINY_PPO}, "ppodice": {"hyperparams": TINY_PPO}, "reinforce": {}},
        **{
            "study.optimizers": ["sgd", "rmsprop", "adam"],
            "study.parameterisations": ["softmax", "squashed_gaussian"],
            "study.step_sizes": {"low": 1e-4, "high": 1e-1, "n": 4},
        },
    )
    sweep = parse_spec(spec)
    assert sweep.kind == "stepsize_study"
    assert sweep.envs == ["sb3_ppodice/TwoGoalDiscrete-v0", "sb3_ppodice/TwoGoal-v0"]
    assert sweep.thresholds == dict.fromkeys(sweep.envs, 100.0) and sweep.diagnostics
    rates = sweep.study["learning_rates"]
    assert rates == study.log_uniform_step_sizes(1e-4, 1e-1, 4, seed=3)
    runs = expand(sweep)
    assert len(runs) == 3 * 3 * 2 * 4 * 2  # algorithms x optimisers x parameterisations x step sizes x seeds
    assert len({run.run_id for run in runs}) == len(runs)
    assert len({run.config_hash for run in runs}) == len(runs) // 2  # the seeds share a configuration
    assert runs == expand(parse_spec(spec))  # deterministic
    assert {run.hyperparams["learning_rate"] for run in runs} == set(rates)
    for run in runs:
        assert run.diagnostics and run.stopping == {"threshold": 100.0, "n_episodes": 2, "max_iterations": 2}
        assert set(run.point) == {"learning_rate", "optimizer", "parameterisation"}
        softmax = run.point["parameterisation"] == "softmax"
        assert run.env_id == ("sb3_ppodice/TwoGoalDiscrete-v0" if softmax else "sb3_ppodice/TwoGoal-v0")
        assert run.hyperparams["policy"] == (
            "MlpPolicy" if softmax else "sb3_ppodice.stepsize.policies.SquashedGaussianActorCriticPolicy"
        )
        if run.algo == "reinforce":
            assert run.hyperparams["optimizer"] == run.point["optimizer"] and "policy_kwargs" not in run.hyperparams
        else:
            assert run.hyperparams["policy_kwargs"]["optimizer_class"] == study.OPTIMIZERS[run.point["optimizer"]]
        assert RunSpec.from_dict(json.loads(json.dumps(run.to_dict()))) == run


def test_plain_sweeps_keep_their_ids():
    """The new RunSpec field is left out of the hash when empty: existing sweeps resume with the same ids."""
    from sb3_ppodice.experiments.spec import config_hash

    sweep = parse_spec({"n_timesteps": 1000, "envs": ["CartPole-v1"], "seeds": [0], "algorithms": {"ppo": {}}})
    run = expand(sweep)[0]
    assert run.stopping == {} and sweep.kind == "sweep"
    legacy = {key: value for key, value in run.to_dict().items() if key != "stopping"}
    assert config_hash(legacy) == run.config_hash


def test_shipped_study_specs_load_and_dry_run(capsys):
    small = load_spec(SWEEPS / "stepsize_small.yml")
    assert small.kind == "stepsize_study" and set(small.algorithms) == {"ppo", "ppodice"}
    assert small.study["optimizers"] == ["adam"] and len(small.study["learning_rates"]) == 8 and len(small.seeds) == 3
    assert len(expand(small)) == 2 * 8 * 3
    full = load_spec(SWEEPS / "stepsize_full.yml")
    assert set(full.algorithms) == {"reinforce", "ppo", "ppodice"}
    assert set(full.study["optimizers"]) == {"sgd", "rmsprop", "adam"}
    assert set(full.study["parameterisations"]) == {"softmax", "squashed_gaussian"}
    assert cli.main(["sweep", "run", str(SWEEPS / "stepsize_full.yml"), "--dry-run", "--out", "/nonexistent/x"]) == 0
    out = capsys.readouterr().out
    assert "step-size study: 3 algorithms" in out and "nothing was written" in out


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"kind": "stepsize"}, "kind"),
        ({"study": None}, "study"),
        ({"study.thresold": 5.0}, "study.thresold"),
        ({"study.step_sizes": {"low": 1e-2, "high": 1e-3, "n": 4}}, "study.step_sizes.high"),
        ({"study.step_sizes": {"low": 0.0, "high": 1e-3, "n": 4}}, "study.step_sizes.low"),
        ({"study.step_sizes": {"low": "1e-4", "high": 1e-3, "n": 4}}, "study.step_sizes.low"),
        ({"study.step_sizes": {"low": 1e-4, "high": 1e-3}}, "study.step_sizes.n"),
        ({"study.step_sizes": {"low": 1e-4, "high": 1e-3, "n": 0}}, "study.step_sizes.n"),
        ({"study.optimizers": ["adam", "adamw"]}, "study.optimizers[1]"),
        ({"study.parameterisations": ["softmx"]}, "study.parameterisations[0]"),
        ({"study.envs": {"softmax": "sb3_ppodice/TwoGoal-v0"}}, "study.envs.softmax"),
        ({"study.envs": {"sofmax": "sb3_ppodice/TwoGoalDiscrete-v0"}}, "study.envs.sofmax"),
        ({"study.optimizers": ["adam", "adam"]}, "study.optimizers"),
        ({"study.n_episodes": 1}, "study.n_episodes"),
        ({"study.max_iterations": -3}, "study.max_iterations"),
        ({"study.seed": -1}, "study.seed"),
        ({"study.threshold": "high"}, "study.threshold"),
        ({"envs": ["CartPole-v1"]}, "envs"),
        ({"thresholds": {"CartPole-v1": 1.0}}, "thresholds"),
        ({"diagnostics": False}, "diagnostics"),
        ({"algorithms": {"ppo": {"grid": {"batch_size": [32, 64]}}}}, "algorithms.ppo.grid"),
        ({"algorithms": {"ppo": {"hyperparams": {"learning_rate": 1e-3}}}}, "algorithms.ppo.hyperparams.learning_rate"),
        (
            {"algorithms": {"ppo": {"hyperparams": {"policy_kwargs": {"optimizer_class": "torch.optim.SGD"}}}}},
            "algorithms.ppo.hyperparams.policy_kwargs.optimizer_class",
        ),
        ({"algorithms": {"reinforce": {"hyperparams": {"optimizer": "sgd"}}}}, "algorithms.reinforce.hyperparams.optimizer"),
        ({"algorithms": {"td3": {}}}, "algorithms.td3"),
    ],
)
def test_bad_study_keys_are_rejected_naming_the_key(changes, key):
    with pytest.raises(SpecError) as info:
        parse_spec(study_spec(**changes))
    assert info.value.key == key, str(info.value)
    assert f"key {key!r}" in str(info.value)


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"study.optimizers": ["adamw"]}, "'adamw' is not one of ['sgd', 'rmsprop', 'adam'] (did you mean 'adam'?)"),
        ({"study.envs": {"sofmax": "x"}}, "unknown key (did you mean 'softmax'?)"),
        ({"study.n_episodes": 1}, "1 is not an integer >= 2"),
        ({"study.step_sizes": {"low": "1e-4", "high": 1e-3, "n": 4}}, "!!float 1e-4"),
        ({"study.thresold": 5.0}, "did you mean 'threshold'"),
    ],
)
def test_study_block_messages_say_what_is_allowed(changes, words):
    with pytest.raises(SpecError) as info:
        parse_spec(study_spec(**changes))
    assert words in str(info.value)


def test_a_bad_value_in_a_study_fails_at_plan_time(tmp_path, capsys):
    spec = study_spec()
    spec["algorithms"]["ppodice"] = {"hyperparams": {**TINY_PPO, "n_disc_steps": 0}}
    with pytest.raises(SpecError, match="n_disc_steps=0 must be an integer >= 1") as info:
        expand(parse_spec(spec))
    assert info.value.key == "algorithms.ppodice"
    path = tmp_path / "study.yml"
    path.write_text(yaml.safe_dump(spec))
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(path), "--dry-run", "--out", str(out)]) == 2
    assert cli.main(["sweep", "run", str(path), "--out", str(out)]) == 2
    assert not out.exists() and "n_disc_steps=0" in capsys.readouterr().err


def test_study_block_only_with_the_study_kind():
    spec = {"n_timesteps": 1000, "envs": ["CartPole-v1"], "seeds": [0], "algorithms": {"ppo": {}}, "study": {}}
    with pytest.raises(SpecError) as info:
        parse_spec(spec)
    assert info.value.key == "study"


# --------------------------------------------------------------------------------------------------------------------
# Outcomes (success / censoring) on a hand-made table


def hand_table():
    nan = float("nan")
    rows = []

    def add(lr, seed, status, reached, hit_iteration, hit_step, iterations, timesteps, final_return=1.0):
        rows.append(
            {
                "run_id": f"r{lr}_{seed}",
                "algo": "ppo",
                "optimizer": "adam",
                "parameterisation": "softmax",
                "env_id": "e",
                "learning_rate": lr,
                "seed": seed,
                "status": status,
                "reached": reached,
                "threshold_iteration": hit_iteration,
                "threshold_timestep": hit_step,
                "iterations": iterations,
                "timesteps": timesteps,
                "final_return": final_return,
                "final_entropy_normalized": 0.5,
            }
        )

    add(1e-3, 0, "ok", True, 40, 20000, 39, 20000, 9.5)  # reached during iteration 40
    add(1e-3, 1, "ok", True, 44, 22000, 43, 22000, 9.5)
    add(1e-2, 0, "ok", True, 10, 5000, 9, 5000, 9.5)
    add(1e-2, 1, "ok", 1.0, 12, 6000, 11, 6000, 9.5)  # a CSV round trip turns True into 1.0
    add(1e-1, 0, "ok", True, 15, 7500, 14, 7500, 9.5)
    add(1e-1, 1, "ok", False, nan, nan, 100, 51200, 0.9)  # censored at the iteration cap
    add(1.0, 0, "ok", False, None, None, 100, 51200, 0.9)
    add(1.0, 1, "ok", False, nan, nan, 80, 51200, 0.9)  # the timestep cap came first
    add(1.0, 2, "failed", nan, nan, nan, nan, nan, nan)  # did not finish: neither success nor censored
    return pd.DataFrame(rows)


def test_success_and_censoring_logic():
    table = study.outcomes(hand_table())
    assert table["success"].tolist() == [True, True, True, True, True, False, False, False, False]
    assert table["censored"].tolist() == [False] * 5 + [True, True, True, False]
    assert table["iterations_to_threshold"].tolist()[:8] == [40, 44, 10, 12, 15, 100, 100, 80]
    assert table["steps_to_threshold"].tolist()[:8] == [20000, 22000, 5000, 6000, 7500, 51200, 51200, 51200]
    assert math.isnan(table["iterations_to_threshold"].iloc[8]) and math.isnan(table["steps_to_threshold"].iloc[8])

    summary = study.summarise(table).set_index("learning_rate")
    assert summary.loc[1e-3, "median_iterations"] == 42 and summary.loc[1e-2, "median_iterations"] == 11
    assert summary.loc[1e-1, "success_rate"] == 0.5 and math.isinf(summary.loc[1e-1, "median_iterations"])
    assert summary.loc[1.0, "n_runs"] == 3 and summary.loc[1.0, "n_ok"] == 2 and summary.loc[1.0, "success_rate"] == 0
    assert math.isinf(summary.loc[1.0, "median_iterations"])

    cliffs = study.find_cliffs(study.summarise(table))
    assert len(cliffs) == 1
    row = cliffs.iloc[0]
    assert row["best_learning_rate"] == 1e-2 and row["best_median_iterations"] == 11
    # 1e-1 has half of its seeds reaching the threshold: not fewer than half, so the cliff is at 1.0
    assert row["cliff_learning_rate"] == 1.0 and row["cliff_success_rate"] == 0.0
    assert row["cliff_mean_final_return"] == pytest.approx(0.9)
    assert any("cliff at 1" in line for line in study.study_findings(study.StudyTables(table, pd.DataFrame(), *_s(table))))


def _s(table):
    summary = study.summarise(table)
    return summary, study.find_cliffs(summary)


def test_no_cliff_when_nothing_reaches():
    table = hand_table()
    table["reached"] = False
    cliffs = study.find_cliffs(study.summarise(study.outcomes(table)))
    assert math.isnan(cliffs.iloc[0]["best_learning_rate"]) and math.isnan(cliffs.iloc[0]["cliff_learning_rate"])


# --------------------------------------------------------------------------------------------------------------------
# Runs


def test_train_one_stops_on_the_lower_bound(tmp_path):
    """A reachable threshold: the run stops at the step where the rule is met and records where."""
    changes = {"study.threshold": -100.0, "study.max_iterations": 50}  # 2 episodes (<= 400 steps) come first
    sweep = parse_spec(study_spec(algorithms={"ppo": {"hyperparams": TINY_PPO}}, **changes))
    run = expand(sweep)[0]
    summary = train_one(run, tmp_path / "run")
    stopping = summary["stopping"]
    assert stopping["reached"] and stopping["threshold_iteration"] >= 1
    assert stopping["timesteps"] == stopping["threshold_timestep"] == summary["timesteps"] < run.n_timesteps
    assert (tmp_path / "run" / "reward_lower_bound.csv").stat().st_size > 0


def test_tiny_study_end_to_end(tmp_path, capsys):
    spec_path = tmp_path / "tiny_study.yml"
    spec_path.write_text(yaml.safe_dump(study_spec()))
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    runs = expand(load_spec(spec_path))
    assert len(runs) == 4  # (ppo, reinforce) x 2 step sizes x 1 seed
    for run in runs:
        result = json.loads((out / run.run_id / "result.json").read_text())
        assert result["status"] == "ok", result.get("error_tail")
        stopping = result["stopping"]
        assert not stopping["reached"] and stopping["iterations"] == 2  # censored at the iteration cap
        entropy = pd.read_csv(out / run.run_id / "diagnostics.csv")
        assert entropy["iteration"].tolist() == [1, 2] and entropy["discretized_entropy_normalized"].between(0, 1).all()

    suffix = next((out / "tables").glob("study_runs.*")).suffix
    read = pd.read_parquet if suffix == ".parquet" else pd.read_csv
    table = read(out / "tables" / f"study_runs{suffix}")
    assert len(table) == 4 and set(table["status"]) == {"ok"} and not table["success"].any() and table["censored"].all()
    assert (table["iterations_to_threshold"] == 2).all() and table["final_entropy_normalized"].notna().all()
    assert set(table["algo"]) == {"ppo", "reinforce"} and table["learning_rate"].nunique() == 2
    assert len(read(out / "tables" / f"study_entropy{suffix}")) == 8
    for name in ("study_iterations", "study_final_return", "study_entropy", "study_final_entropy"):
        path = out / "figures" / f"{name}.png"
        assert path.read_bytes().startswith(PNG) and path.stat().st_size > 5000, name
    report = (out / "report.md").read_text()
    assert "## Step-size study" in report and "figures/study_entropy.png" in report
    assert "0/2 finished runs reached the threshold" in report
    # rebuildable: sweep report gives the same table
    assert cli.main(["sweep", "report", str(out)]) == 0
    pd.testing.assert_frame_equal(read(out / "tables" / f"study_runs{suffix}"), table)
