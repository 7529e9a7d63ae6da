"""The committed runs of the shipped sweeps whose meaning has not changed keep their ids: a default that moves
(version 0.3's ``divergence_estimator="auto"``) must not orphan them, so their sweeps resume and skip what is done."""

import json
from pathlib import Path

import pytest

from sb3_ppodice.experiments import expand, load_spec

REPO = Path(__file__).resolve().parents[2]

#: Sweeps whose every PPODICE entry pins what it runs (the paper's hyperparameter file, which names the joint estimate
#: since version 0.3, or keys of their own). An entry that leaves a moved default to the zoo file changes meaning
#: with it, and so its id, on purpose (sweeps/defaults_cartpole.yml, the zoo file's atari_check entry).
PINNED = ["mujoco_v5_02", "hopper_lr", "screen_hopper", "screen_action_scale", "screen_cartpole"]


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


def test_an_entry_without_the_estimator_is_planned_with_auto_and_an_id_of_its_own() -> None:
    """Before version 0.3 an entry without the key ran the joint estimate; planned today it runs "auto", so its id must
    differ from the one it had then, which an entry that names "joint" keeps."""
    from sb3_ppodice.experiments.plan import parse_spec
    from sb3_ppodice.experiments.spec import config_hash

    entry = {"class": "sb3_ppodice.PPODICE", "hyperparams": {"n_steps": 64, "batch_size": 64}}
    joint = {"class": "sb3_ppodice.PPODICE", "hyperparams": {"n_steps": 64, "batch_size": 64, "divergence_estimator": "joint"}}
    spec = {"name": "t", "n_timesteps": 128, "envs": ["CartPole-v1"], "seeds": [0], "algorithms": {"a": entry, "b": joint}}
    by_algo = {run.algo: run for run in expand(parse_spec(spec))}
    assert by_algo["a"].hyperparams["divergence_estimator"] == "auto"
    # the same entry as planned before the key existed, under b's name
    before = {**by_algo["a"].to_dict(), "algo": "b", "hyperparams_source": by_algo["b"].hyperparams_source}
    before["hyperparams"] = {k: v for k, v in before["hyperparams"].items() if k != "divergence_estimator"}
    assert config_hash(before) == by_algo["b"].config_hash  # "joint" named: the id of old
    assert by_algo["a"].config_hash != by_algo["b"].config_hash
