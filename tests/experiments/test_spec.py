"""Sweep specs: expansion, deterministic run ids, precedence, and bad specs rejected before anything runs."""

import copy
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from scipy import stats as sp_stats

from sb3_ppodice.experiments import cli, integration
from sb3_ppodice.experiments.plan import expand, load_spec, parse_overrides, parse_spec
from sb3_ppodice.experiments.spec import SpecError
from sb3_ppodice.experiments.stats import smallest_p_value

REPO = Path(__file__).resolve().parents[2]

BASE = {
    "name": "unit",
    "n_timesteps": 2048,
    "envs": ["CartPole-v1"],
    "seeds": [0, 1],
    "evaluation": {"freq": 1024, "n_episodes": 2},
    "algorithms": {
        "ppo": {"grid": {"learning_rate": [1.0e-3, 3.0e-4], "batch_size": [64, 128]}},
        "ppodice": {"hyperparams": {"n_disc_steps": 1}},
    },
}


def spec(**changes):
    data = copy.deepcopy(BASE)
    data.update(changes)
    return data


def test_expand_counts_order_and_ids():
    runs = expand(parse_spec(spec()))
    assert len(runs) == 2 * 2 * 2 + 1 * 2  # ppo: 4 grid points x 2 seeds; ppodice: 1 x 2
    ids = [run.run_id for run in runs]
    assert len(set(ids)) == len(ids)
    assert ids == [run.run_id for run in expand(parse_spec(spec()))]  # deterministic
    first = runs[0]
    assert first.run_id == f"ppo/CartPole-v1/{first.config_hash}/seed_0"
    assert first.point == {"learning_rate": 1.0e-3, "batch_size": 64}
    # seeds share a hash, grid points do not
    assert runs[0].config_hash == runs[1].config_hash and runs[0].config_hash != runs[2].config_hash
    assert len({run.config_hash for run in runs}) == 5


def test_precedence_file_entry_then_fixed_then_grid_then_command_line():
    sweep = parse_spec(spec())
    runs = expand(sweep, parse_overrides(["ppo.n_epochs=3"], sweep))
    ppo = runs[0].hyperparams
    entry, _ = integration.load_entry("ppo", integration.ALGORITHMS["ppo"], "CartPole-v1", None)
    assert ppo["gamma"] == entry["gamma"]  # from the selected file entry
    assert ppo["learning_rate"] == 1.0e-3 and ppo["batch_size"] == 64  # the grid point replaces the entry's value
    assert ppo["n_epochs"] == 3  # the command line wins over everything
    assert ppo["n_timesteps"] == 2048  # the sweep's length, not the entry's
    dice = next(run for run in runs if run.algo == "ppodice").hyperparams
    assert dice["n_disc_steps"] == 1  # the spec's fixed hyperparameter
    assert dice.get("n_epochs") != 3  # an override naming ppo leaves ppodice alone


def test_hash_covers_resolved_config_and_package_version(monkeypatch):
    base = expand(parse_spec(spec()))[0].config_hash
    changed = copy.deepcopy(BASE)
    changed["algorithms"]["ppo"]["hyperparams"] = {"gamma": 0.9}
    assert expand(parse_spec(changed))[0].config_hash != base
    monkeypatch.setattr(integration, "package_version", lambda: "999.0.0")
    assert expand(parse_spec(spec()))[0].config_hash != base


@pytest.mark.parametrize(
    "changes, key, words",
    [
        ({"algorithms": {"ppo2": {}}}, "algorithms.ppo2", "unknown algorithm"),
        ({"envs": ["CartPole-v9"]}, "envs[0]", "unknown env"),
        ({"algorithms": {"ppo": {"grid": {"learning_rate": []}}}}, "algorithms.ppo.grid.learning_rate", "non-empty list"),
        ({"algorithms": {"ppo": {"grid": {}}}}, "algorithms.ppo.grid", "empty grid"),
        ({"seeds": [0, 1, 1]}, "seeds", "duplicate seeds [1]"),
        (
            {"algorithms": {"ppo": {"grid": {"learning_rate": [1.0e-3, "3e-4"]}}}},
            "algorithms.ppo.grid.learning_rate[1]",
            "3.0e-4",
        ),
        ({"n_timesteps": "1e6"}, "n_timesteps", "not a positive integer"),
        ({"algorithms": {"ppo": {"hyperparams": {"batch_size": "64"}}}}, "algorithms.ppo.hyperparams.batch_size", "a number"),
        ({"algorithms": {"ppo": {"hyperparams": {"batch_sise": 64}}}}, "algorithms.ppo.hyperparams.batch_sise", "batch_size"),
        ({"seeds": [0, "1"]}, "seeds[1]", "not a non-negative integer"),
        ({"evaluation": {"freq": 0}}, "evaluation.freq", "positive integer"),
        ({"algorithms": {"td3": {}}}, "algorithms.td3", "Box"),
        (
            {"algorithms": {"ppo": {"grid": {"learning_rate": [1.0e-3, 1.0e-3]}}}},
            "algorithms.ppo.grid.learning_rate[1]",
            "duplicate",
        ),
        ({"algorithm": {}}, "algorithm", "did you mean 'algorithms'"),
        ({"algorithms": {"ppo": {"class": "no_such_module.Algo"}}}, "algorithms.ppo.class", "cannot"),
        # typed blocks: strict types (nothing coerced), unknown nested keys with a suggestion
        ({"evaluation": {"freqq": 5}}, "evaluation.freqq", "did you mean 'freq'"),
        ({"evaluation": {"deterministic": "yes"}}, "evaluation.deterministic", "'yes' is not true or false"),
        ({"seeds": [True]}, "seeds[0]", "True is not a non-negative integer"),
        ({"thresholds": {"CartPole-v1": float("nan")}}, "thresholds.CartPole-v1", "not a finite number"),
        ({"thresholds": {"CartPole-v1": "4.5e2"}}, "thresholds.CartPole-v1", "!!float 4.5e2"),
        ({"comparisons": {"metric": "auc"}}, "comparisons.metric", "not one of ['final_eval_return'"),
        ({"bootstrap": {"n_resamples": 2.5}}, "bootstrap.n_resamples", "2.5 is not a positive integer"),
        ({"bootstrap": {"seed": -1}}, "bootstrap.seed", "-1 is not a non-negative integer"),
        ({"algorithms": {}}, "algorithms", "expected a non-empty mapping"),
        ({"algorithms": {"ppo": {"hyperparam": {}}}}, "algorithms.ppo.hyperparam", "did you mean 'hyperparams'"),
        ({"algorithms": {"ppo": {"hyperparams_file": ""}}}, "algorithms.ppo.hyperparams_file", "a non-empty string"),
        ({"diagnostics": 1}, "diagnostics", "1 is not true or false"),
        ({"algorithms": {"ppo": {"grid": {"n_steps": [64.5]}}}}, "algorithms.ppo.grid.n_steps[0]", "expected int"),
        ({"algorithms": {"ppo": {"hyperparams": {"gamma": float("nan")}}}}, "algorithms.ppo.hyperparams.gamma", "finite"),
        (
            {"algorithms": {"ppo": {"grid": {"learning_rate": [float("inf")]}}}},
            "algorithms.ppo.grid.learning_rate[0]",
            "finite",
        ),
        (
            {"algorithms": {"ppo": {"hyperparams": {"normalize": {"norm_ob": True}}}}},
            "algorithms.ppo.hyperparams.normalize.norm_ob",
            "VecNormalize",
        ),
        ({"algorithms": {1: {}}}, "algorithms.1", "not a string (quote it"),
        ({"thresholds": {1: 3.0}}, "thresholds.1", "not a string (quote it"),
        (
            {"algorithms": {"ppo": {"class_name": "stable_baselines3.PPO"}}},
            "algorithms.ppo.class_name",
            "did you mean 'class'",
        ),
        ({"comparisons": {"baseline": ""}}, "comparisons.baseline", "not one of the sweep's algorithms"),
        ({"kind": ["sweep"]}, "kind", "is not a string"),
        ({"seeds": "0"}, "seeds", "(a non-negative integer each)"),
        ({"evaluation": 5}, "evaluation", "5 is not a mapping or null"),
    ],
)
def test_bad_specs_are_rejected_naming_the_key(changes, key, words):
    with pytest.raises(SpecError) as info:
        parse_spec(spec(**changes))
    assert info.value.key == key
    assert words in str(info.value) and repr(key) in str(info.value)


def test_whole_number_counts_are_read_as_integers():
    sweep = parse_spec(spec(n_timesteps=1.0e4, evaluation={"freq": 5.0e3}, bootstrap={"seed": 1.0}))
    assert sweep.bootstrap == {"n_resamples": 2000, "seed": 1} and type(sweep.bootstrap["seed"]) is int
    assert sweep.n_timesteps == {"CartPole-v1": 10_000} and type(sweep.n_timesteps["CartPole-v1"]) is int
    assert sweep.evaluation.freq == 5000 and type(sweep.evaluation.freq) is int


def test_bad_spec_file_runs_nothing_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "bad.yml"
    path.write_text(yaml.safe_dump(spec(seeds=[3, 3])))
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(path), "--out", str(out)]) == 2
    assert "'seeds'" in capsys.readouterr().err
    assert not out.exists()


def test_bad_override_is_rejected():
    sweep = parse_spec(spec())
    with pytest.raises(SpecError, match="learning_rate"):
        parse_overrides(["learning_rate=fast"], sweep)
    with pytest.raises(SpecError, match="not one of the sweep's algorithms"):
        parse_overrides(["sac.gamma=0.9"], sweep)


def test_smallest_p_value_matches_scipy_exact_test():
    for n in (2, 3, 5):
        a, b = np.arange(n) + 100.0, np.arange(n, dtype=float)
        p = sp_stats.mannwhitneyu(a, b, alternative="two-sided", method="exact").pvalue
        assert smallest_p_value(n, n) == pytest.approx(p)
    assert smallest_p_value(3, 3) == pytest.approx(0.1)
    assert smallest_p_value(5, 5) == pytest.approx(2 / math.comb(10, 5))


def test_dry_run_prints_plan_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        cli.main(["sweep", "run", str(REPO / "sweeps" / "quick.yml"), "--dry-run", "--out", str(out), "--workers", "2"]) == 0
    )
    text = capsys.readouterr().out
    assert "6 runs" in text and "core-hours" in text and "0.1" in text and "unreachable" in text
    assert not out.exists()


def test_shipped_stability_study_plans_180_runs(capsys):
    sweep = load_spec(REPO / "sweeps" / "stability_study.yml")
    runs = expand(sweep)
    assert len(runs) == 180 and len({run.run_id for run in runs}) == 180
    assert {run.algo for run in runs} == {"ppo", "ppodice", "td3"}
    assert {run.env_id for run in runs} == {"HalfCheetah-v5", "Hopper-v5"}
    assert all(run.n_timesteps == 1_000_000 for run in runs)
    assert (
        cli.main(["sweep", "run", str(REPO / "sweeps" / "stability_study.yml"), "--dry-run", "--out", "/nonexistent/x"]) == 0
    )
    text = capsys.readouterr().out
    assert "180 runs" in text and "0.007937" in text


def test_shipped_quick_sweep_is_ppodice_vs_ppo_three_seeds():
    runs = expand(load_spec(REPO / "sweeps" / "quick.yml"))
    assert {run.algo for run in runs} == {"ppo", "ppodice"} and {run.seed for run in runs} == {0, 1, 2}


def test_run_spec_round_trips_as_plain_data():
    import json

    from sb3_ppodice.experiments.spec import RunSpec

    run = expand(parse_spec(spec()))[0]
    assert RunSpec.from_dict(json.loads(json.dumps(run.to_dict()))) == run


def test_run_ids_do_not_depend_on_where_the_package_is_installed(tmp_path):
    """The shipped files enter the hash by their package-relative name, however the spec reaches them."""
    from sb3_ppodice.experiments import integration

    _, shipped = integration.load_entry("ppo", integration.ALGORITHMS["ppo"], "CartPole-v1", None)
    assert shipped == "sb3_ppodice/hyperparams/ppo.yml [CartPole-v1]"
    package = Path(integration.__file__).resolve().parents[1]
    roundabout = package / "hyperparams" / ".." / "hyperparams" / "paper" / "ppo.yml"
    _, paper = integration.load_entry("ppo", integration.ALGORITHMS["ppo"], "Hopper-v5", str(roundabout))
    assert paper == "sb3_ppodice/hyperparams/paper/ppo.yml [Hopper-v5]"
    own = tmp_path / "mine.yml"
    own.write_text("CartPole-v1:\n  policy: MlpPolicy\n")
    assert integration.load_entry("ppo", integration.ALGORITHMS["ppo"], "CartPole-v1", str(own))[1] == f"{own} [CartPole-v1]"


def test_a_shipped_spec_runs_by_name_from_anywhere(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert "quick" in cli.shipped_specs() and "mujoco_v5" in cli.shipped_specs()
    assert cli.main(["sweep", "run", "quick", "--dry-run", "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "using the shipped spec" in captured.err and "Sweep 'quick'" in captured.out
    assert cli.main(["sweep", "run", "quik", "--dry-run"]) == 2
    assert "neither a spec file nor a shipped spec" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_sweep_schema_lists_every_key_from_the_models(capsys):
    from sb3_ppodice.experiments.spec import SweepFile

    assert cli.main(["sweep", "schema"]) == 0
    lines = capsys.readouterr().out.splitlines()
    keys = {line.split()[0] for line in lines[1:]}
    assert {field.alias or name for name, field in SweepFile.model_fields.items()} <= keys
    assert {"evaluation.freq", "algorithms.<name>.class", "bootstrap.seed", "comparisons.metric"} <= keys
    freq = next(line for line in lines if line.startswith("evaluation.freq "))
    assert "a positive integer" in freq and "10000" in freq
    assert cli.main(["sweep", "schema", "--json"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["additionalProperties"] is False and set(schema["required"]) == {
        "envs",
        "seeds",
        "n_timesteps",
        "algorithms",
    }


@pytest.mark.parametrize(
    "kind, rows",
    [
        ("stepsize_study", {"algorithms", "study.step_sizes.low", "study.threshold", "study.optimizers"}),
        ("stepsize_batched", {"name", "study.step_sizes.n", "study.baseline", "study.approximators"}),
    ],
)
def test_sweep_schema_of_each_kind(capsys, kind, rows):
    assert cli.main(["sweep", "schema", "--kind", kind]) == 0
    keys = {line.split()[0] for line in capsys.readouterr().out.splitlines()[1:]}
    assert rows <= keys
    assert cli.main(["sweep", "schema", "--kind", kind, "--json"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert "study" in schema["properties"]

    def refs(node):  # every $ref of the schema, anywhere
        if isinstance(node, dict):
            yield from ([node["$ref"]] if "$ref" in node else [])
            for value in node.values():
                yield from refs(value)
        elif isinstance(node, list):
            for value in node:
                yield from refs(value)

    for ref in refs(schema):
        assert ref.split("/")[-1] in schema["$defs"], ref


@pytest.mark.parametrize("name", cli.shipped_specs())
def test_every_shipped_spec_plans(name, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", name, "--dry-run", "--out", str(out)]) == 0
    assert "nothing was written" in capsys.readouterr().out and not out.exists()


def test_the_wall_time_of_a_dry_run_is_at_least_its_longest_run(tmp_path, capsys):
    assert cli.main(["sweep", "run", "bipedal_ppodice", "--dry-run", "--workers", "2", "--out", str(tmp_path / "o")]) == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if "wall time with 2 worker(s)" in line)
    core_hours = float(line.split("about ")[1].split(" core-hours")[0])
    wall = line.split("wall time with 2 worker(s): about ")[1]
    assert wall.endswith(" h") and abs(float(wall[:-2]) - core_hours) < 0.06  # one run: no speed-up from 2 workers


@pytest.mark.parametrize(
    "module, extra",
    [("gymnasium.envs.mujoco.sb3_ppodice_absent", "mujoco"), ("gymnasium.envs.box2d.sb3_ppodice_absent", "box2d")],
)
def test_an_env_whose_package_is_missing_is_refused_with_its_extra(module, extra, tmp_path, capsys):
    # an env registered, as gymnasium registers MuJoCo's without mujoco installed, whose module cannot be imported
    env_id = f"Sb3PpodiceAbsent{extra.capitalize()}-v0"
    gym.register(env_id, entry_point=f"{module}:Env")
    try:
        path = tmp_path / "spec.yml"
        path.write_text(yaml.safe_dump(spec(envs=[env_id])))
        out = tmp_path / "out"
        assert cli.main(["sweep", "run", str(path), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "'envs[0]'" in err or "envs[0]" in err
        assert f"pip install 'sb3-ppodice[{extra}]'" in err and env_id in err
        assert not out.exists()
    finally:
        del gym.registry[env_id]
        integration.missing_env_dependency.cache_clear()


def test_an_installed_env_passes_the_dependency_check():
    assert integration.missing_env_dependency("CartPole-v1") is None
    assert integration.missing_env_dependency("Hopper-v5") is None  # the mujoco extra is installed here and in CI


def test_the_plan_time_check_sees_the_entrys_n_envs_from_one_built_env(monkeypatch):
    from sb3_ppodice.experiments import config, integration

    built = []
    original = config.make_vec_env_from_hyperparams

    def counting(*args, **kwargs):
        env = original(*args, **kwargs)
        built.append(env.num_envs)
        return env

    monkeypatch.setattr(config, "make_vec_env_from_hyperparams", counting)
    entry = {"policy": "MlpPolicy", "n_timesteps": 64, "n_steps": 1, "batch_size": 2}
    # PPO refuses a rollout of one sample (n_steps x n_envs = 1) with normalised advantages, and takes two
    with pytest.raises(ValueError, match="n_steps"):
        integration.check_values("stable_baselines3.PPO", "CartPole-v1", {**entry, "n_envs": 1})
    integration.check_values("stable_baselines3.PPO", "CartPole-v1", {**entry, "n_envs": 2})
    assert built == [1, 1]  # one env stands for the entry's n_envs


def test_the_spaces_only_env_repeats_its_one_env_and_cannot_step():
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_ppodice.experiments.config import SpacesOnlyVecEnv

    env = SpacesOnlyVecEnv(make_vec_env("CartPole-v1", n_envs=1), 8)
    assert env.num_envs == 8 and env.observation_space.shape == (4,)
    assert env.get_attr("spec")[0].id == "CartPole-v1" and len(env.get_attr("spec")) == 8
    assert len(env.get_attr("spec", [2, 3])) == 2
    assert not hasattr(env, "no_such_attribute")  # forwarded to the one env, as a VecEnvWrapper does
    with pytest.raises(RuntimeError, match="cannot step"):
        env.step_async(np.zeros(8, dtype=int))
    env.close()
