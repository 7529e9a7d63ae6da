"""The committed runs of the shipped sweeps whose meaning has not changed keep their ids: a default that moves
(version 0.3's ``divergence_estimator="auto"``) must not orphan them, so their sweeps resume and skip what is done."""

import json
from pathlib import Path

import pytest

from sb3_ppodice.experiments import expand, load_spec

REPO = Path(__file__).resolve().parents[2]

#: Sweeps whose every entry pins what it runs (the paper's hyperparameter file, which names the joint estimate since
#: version 0.3, or keys of their own). The sweeps on the zoo file (hyperparams/ppodice.yml) changed meaning with 0.3
#: (its entries now take "auto", the chain rule) and so their ids, on purpose.
PINNED = ["mujoco_v5_02", "hopper_lr", "screen_hopper", "screen_action_scale", "td3_hopper"]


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
