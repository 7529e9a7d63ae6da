"""The committed runs of the shipped sweeps whose meaning has not changed keep their ids: a key added later
(``divergence_estimator``) must not orphan them, so their sweeps resume and skip what is done."""

import json
from pathlib import Path

import pytest

from sb3_ppodice.experiments import expand, load_spec

REPO = Path(__file__).resolve().parents[2]

#: Sweeps whose every PPODICE entry pins what it runs (the paper's or the zoo's hyperparameter file, which name the
#: joint estimate, or keys of their own); sweeps/defaults_cartpole.yml left later keys to the zoo file, whose defaults
#: moved with version 0.2, so its committed ids are history.
PINNED = ["mujoco_v5_02", "hopper_lr", "screen_hopper", "screen_action_scale", "screen_cartpole", "atari_check"]


@pytest.mark.parametrize("sweep", PINNED)
def test_a_pinned_sweep_plans_the_ids_of_its_committed_runs(sweep: str) -> None:
    plan = REPO / "benchmarks" / "results" / sweep / "plan.json"
    if not plan.is_file():
        pytest.fail(f"benchmarks/results/{sweep} is not committed")
    runs = json.loads(plan.read_text())["runs"]
    committed = {f"{r['algo']}/{r['env_id']}/{r['config_hash']}/seed_{r['seed']}" for r in runs}
    planned = {run.run_id for run in expand(load_spec(REPO / "sweeps" / f"{sweep}.yml"))}
    assert committed - planned == set()


def test_the_paper_file_names_the_joint_estimate_and_its_hash_leaves_it_out() -> None:
    runs = expand(load_spec(REPO / "sweeps" / "mujoco_v5_02.yml"))
    by_algo = {run.algo: run for run in runs if run.env_id == "Hopper-v5" and run.seed == 0}
    assert by_algo["ppodice"].hyperparams["divergence_estimator"] == "joint"
    assert by_algo["ppodice_chain"].hyperparams["divergence_estimator"] == "chain"
    assert by_algo["ppodice"].config_hash == "a383df1277"  # as committed before the key existed


def test_naming_the_joint_estimate_keeps_the_id_of_old() -> None:
    """An entry that names "joint" has the id it had before the key existed; one that names "chain" an id of its own."""
    from sb3_ppodice.experiments.plan import parse_spec
    from sb3_ppodice.experiments.spec import config_hash

    small = {"n_steps": 64, "batch_size": 64}
    entries = {
        "a": {"class": "sb3_ppodice.PPODICE", "hyperparams": {**small, "divergence_estimator": "joint"}},
        "b": {"class": "sb3_ppodice.PPODICE", "hyperparams": {**small, "divergence_estimator": "chain"}},
    }
    spec = {"name": "t", "n_timesteps": 128, "envs": ["CartPole-v1"], "seeds": [0], "algorithms": entries}
    by_algo = {run.algo: run for run in expand(parse_spec(spec))}
    assert by_algo["a"].hyperparams["divergence_estimator"] == "joint"
    before = by_algo["a"].to_dict()  # as planned before the key existed
    before["hyperparams"] = {k: v for k, v in before["hyperparams"].items() if k != "divergence_estimator"}
    assert config_hash(before) == by_algo["a"].config_hash
    chain = {**by_algo["b"].to_dict(), "algo": "a", "hyperparams_source": by_algo["a"].hyperparams_source}
    assert config_hash(chain) != by_algo["a"].config_hash
