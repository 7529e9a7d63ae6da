"""The generated blocks of docs/defaults.md, docs/results.md and docs/stepsize_study.md are exactly what their
scripts rebuild from the committed run folders and panels, and each check can fail."""

from importlib import import_module
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: generator (a module of devtools.docs) -> the sweep folders it reads
SCRIPTS = {
    "defaults": ["screen_cartpole", "screen_hopper", "defaults_cartpole", "defaults_hopper"],
    "results": ["mujoco_v5", "td3_hopper", "bipedal_ppodice"],
    "hopper_lr": ["hopper_lr", "mujoco_v5", "mujoco_v5_02"],
    "action_scale": ["screen_action_scale", "hopper_lr"],
    "chain": [],
    "stepsize": ["stepsize_seed"],
    "spec_keys": [],
    "stepsize_ppo": ["stepsize_batched_small", "stepsize_ppo_small", "stepsize_small_mlp"],
    "stepsize_entropy": ["stepsize_ppo_entropy"],
    "cliff": ["cliff_ppodice"],
}


def load_script(name: str):
    return import_module(f"devtools.docs.{name}")


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_committed_tables_match_a_regeneration(name: str) -> None:
    for sweep in SCRIPTS[name]:
        if not (REPO / "benchmarks" / "results" / sweep / "plan.json").is_file():
            pytest.fail(f"benchmarks/results/{sweep} is not committed")
    assert load_script(name).main(["--check"]) == 0


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_the_check_can_fail(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = load_script(name)
    doc = tmp_path / "doc.md"
    # every block the script writes, each stale
    begins = getattr(module, "BEGINS", (module.BEGIN,))
    doc.write_text("x\n" + "".join(f"{begin}\n| a stale table |\n{module.END}\n" for begin in begins))
    monkeypatch.setattr(module, "DOC", doc)
    assert module.main(["--check"]) == 1


def test_every_finished_mujoco_run_is_counted() -> None:
    module = load_script("results")
    finished = sum(
        1
        for path in (REPO / "benchmarks" / "results" / module.SWEEP).rglob("result.json")
        if '"status": "ok"' in path.read_text()
    )
    assert f"\n{finished} of 30 planned runs finished" in module.generated_block()


def test_every_finished_stepsize_panel_is_counted() -> None:
    module = load_script("stepsize")
    finished = len(list((REPO / "benchmarks" / "results" / "stepsize_seed" / "panels").glob("*/panel.json")))
    assert f"\n{finished} of 12 panels finished" in module.generated_block()


def _tables(rows: list[dict], curves: list[tuple]):
    import pandas as pd

    from sb3_ppodice.experiments.collect import Tables

    frame = pd.DataFrame(curves, columns=["run_id", "env_id", "source", "timestep", "value"])
    return Tables(pd.DataFrame(rows), frame, pd.DataFrame(columns=["run_id", "key", "timestep", "value"]), {})


def test_td3_section_compares_at_the_td3_budget() -> None:
    """Each PPO-family run is read at its last evaluation at or before TD3's budget, not at its own end."""
    module = load_script("results")
    td3 = _tables(
        [{"run_id": f"td3/{s}", "seed": s, "status": "ok", "n_timesteps": 300, "wall_time_s": 600.0} for s in (0, 1)],
        [("td3/0", "Hopper-v5", "eval", 300, 100.0), ("td3/1", "Hopper-v5", "eval", 300, 200.0)],
    )
    main = _tables(
        [
            {"run_id": "ppo/0", "seed": 0, "status": "ok", "env_id": "Hopper-v5", "algo": "ppo"},
            {"run_id": "ppo/1", "seed": 1, "status": "ok", "env_id": "Hopper-v5", "algo": "ppo"},
        ],
        [("ppo/0", "Hopper-v5", "eval", t, v) for t, v in ((100, 1.0), (250, 10.0), (350, 99.0))]
        + [("ppo/1", "Hopper-v5", "eval", t, v) for t, v in ((300, 30.0), (1000, 99.0))],
    )
    text = module.td3_lines(main, td3)
    assert "| 2 | 0: 100 / 1: 200 | 150 +- 71 | 10.0 min |" in text
    assert "evaluated at 300) | 2 | 0: 10 / 1: 30 | 20 +- 14 | - |" in text
    assert module.td3_lines(main, None).startswith("(not run yet")


def test_bipedal_section_gives_the_100_episode_verdict(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    module = load_script("results")
    monkeypatch.setattr(module, "REPO", tmp_path)
    run_id = "ppodice/BipedalWalker-v3/abc/seed_0"
    tables = _tables(
        [{"run_id": run_id, "status": "ok", "n_timesteps": 5_000_000, "final_eval_return": 301.25, "wall_time_s": 7200.0}], []
    )
    assert "not evaluated yet" in module.bipedal_lines(tables)
    folder = tmp_path / "benchmarks" / "results" / module.BIPEDAL_SWEEP / run_id
    folder.mkdir(parents=True)
    verdict = {"mean": 299.5, "std": 12.25, "min": 250.0, "threshold": 300.0, "solved": False}
    (folder / module.VERDICT_NAME).write_text(json.dumps(verdict))
    text = module.bipedal_lines(tables)
    assert "| 5,000,000 | 301.2 | 299.50 +- 12.25 (min 250.00) | not solved (the bar: mean > 300) | 2.0 h |" in text
    (folder / "checkpoint.json").write_text(json.dumps({"timesteps": 786432}))
    assert module.bipedal_lines(None) == (
        "(in progress: checkpoint at 786,432 timesteps; `sb3-ppodice sweep run sweeps/bipedal_ppodice.yml"
        " --out benchmarks/results/bipedal_ppodice --workers 1` resumes it)"
    )


def test_hopper_lr_counts_collapses_and_health_by_hand(tmp_path: Path) -> None:
    """A run collapses when its final evaluation is below half of its best; lambda and D are read after 100k only."""
    import numpy as np
    import pandas as pd

    from sb3_ppodice.experiments.collect import Tables

    module = load_script("hopper_lr")
    runs = pd.DataFrame(
        [
            {
                "run_id": f"ppo/{s}",
                "algo": "ppo",
                "seed": s,
                "status": status,
                "hp.learning_rate": "lin_3.0e-3",
                "final_eval_return": v,
            }
            for s, status, v in ((0, "ok", 400.0), (1, "ok", 900.0), (2, "missing", float("nan")))
        ]
    )
    curves = pd.DataFrame(
        [(f"ppo/{s}", "eval", t, v) for s, t, v in ((0, 10, 1000.0), (0, 20, 400.0), (1, 10, 1000.0), (1, 20, 900.0))],
        columns=["run_id", "source", "timestep", "value"],
    )
    empty = pd.DataFrame(columns=["run_id", "key", "timestep", "value"])
    text = module.return_table(Tables(runs, curves, empty, {}))
    assert "| 3e-3 | PPO | 2 / 3 | 0: 400 / 1: 900 | 650 +- 354 | 0.544 | 1,000 | 1 of 2 |" in text
    floor = module.TARGET_LAMBDA_BOUNDS[0]
    diagnostics = pd.DataFrame(
        [("r", "train/dice_lambda", t, lam) for t, lam in ((50_000, 5.0), (150_000, floor), (250_000, 0.5))]
        + [
            ("r", "train/divergence_heldout", t, d)
            for t, d in ((50_000, 0.0), (150_000, 0.0), (250_000, 0.3), (350_000, -0.2))
        ]
        + [("r", "train/disc_active_fraction", t, a) for t, a in ((1, 0.1), (2, 0.9), (3, 1.0))],
        columns=["run_id", "key", "timestep", "value"],
    )
    health = module.health_row(diagnostics, ["r"])
    assert health == {
        "active_median": 0.9,
        "active_min": 0.9,
        "constant_share": 1 / 3,
        "lambda_above_floor": 0.5,
        "lambda_max": 0.5,
    }
    step = module.step_row(diagnostics, ["r"])
    assert (step["heldout_median"], step["heldout_broken"]) == (0.0, 0.0)
    assert np.isnan(step["approx_kl"]) and np.isnan(step["divergence"])
    broken = pd.concat(
        [diagnostics, pd.DataFrame([("r", "train/divergence_heldout", 450_000, -30.0)], columns=diagnostics.columns)]
    )
    assert module.step_row(broken, ["r"])["heldout_broken"] == 0.25  # 1 of the 4 held-out values after 100k
    stderr = tmp_path / "stderr.txt"
    stderr.write_text(f"RuntimeWarning: PPODICE: {module.DEAD_WARNING} at timestep 122880")
    assert module.dead_warnings({"r": tmp_path, "s": tmp_path / "absent"}, ["r", "s"]) == 1


def test_action_scale_bins_by_hand() -> None:
    """An update logged at 100,352 steps is in [100k, 200k); one past the 1M budget joins the last bin."""
    import pandas as pd

    module = load_script("action_scale")
    rows = [("r", "train/approx_kl", t, v) for t, v in ((100_000, 1.0), (100_352, 2.0), (150_000, 4.0), (1_001_472, 8.0))]
    rows += [("r", "train/approx_kl", 950_000, 6.0), ("other", "train/approx_kl", 100_352, 99.0)]
    frame = module.binned(pd.DataFrame(rows, columns=["run_id", "key", "timestep", "value"]), "r")
    assert frame["train/approx_kl"].to_dict() == {0: 1.0, 100_000: 3.0, 900_000: 7.0}
    assert list(frame.columns) == list(module.KEYS)


def test_a_later_entry_is_a_family_of_its_own() -> None:
    """The chain-rule arm of the 0.2 sweep joins its own Holm family: the 0.2 defaults' adjusted p-values stay."""
    import pandas as pd

    from sb3_ppodice.experiments import analysis

    module = load_script("results")
    runs = module._with_02(module.collect(REPO / "benchmarks" / "results" / module.SWEEP)).runs
    runs = runs[runs["algo"] != module.ALGO_02_CHAIN]  # whatever has landed of it: replaced by a copy below
    before = module._comparisons(runs, analysis.group_table(runs, 200, 0))
    chain = runs[runs["algo"] == module.ALGO_02].assign(algo=module.ALGO_02_CHAIN)
    both = pd.concat([runs, chain], ignore_index=True)
    after = module._comparisons(both, analysis.group_table(both, 200, 0))
    columns = ["algo", "env_id", "mann_whitney_p_holm"]
    assert (
        before[columns]
        .reset_index(drop=True)
        .equals(after[after["algo"] != module.ALGO_02_CHAIN][columns].reset_index(drop=True))
    )
    mine, theirs = (after[after["algo"] == algo].set_index("env_id") for algo in (module.ALGO_02_CHAIN, module.ALGO_02))
    assert len(mine) == 2 and (mine["mann_whitney_p_holm"] == theirs["mann_whitney_p_holm"]).all()  # the same values
    assert module.later_counts(both) == "10 of 10 at version 0.2's defaults, 10 of 10 with the chain-rule estimate"
    assert module.later_counts(runs) == "10 of 10 at version 0.2's defaults"


def test_figure5_medians_per_decade_by_hand(tmp_path: Path) -> None:
    """Each entry's median normalised entropy per decade, diverged agents counted, entries not run named."""
    import pandas as pd

    module = load_script("stepsize_entropy")
    labels = [label for label, _, _ in module.entries()]
    assert labels == ["REINFORCE", "PPO, ent_coef 0", "PPO, ent_coef 0.01", "PPO, ent_coef 0.1"]
    rows = [
        # entry, step size, normalised entropy, diverged, success
        ("REINFORCE", 1e-3, 0.9, False, True),
        ("REINFORCE", 5e-3, 0.5, False, True),
        ("REINFORCE", 2e-3, 0.4, False, True),
        ("REINFORCE", 0.5, 0.0, False, False),
        ("PPO, ent_coef 0", 1e-3, 0.8, False, True),
        ("PPO, ent_coef 0", 5e-3, float("nan"), True, False),
        ("PPO, ent_coef 0", 2e-3, 0.6, False, True),
        ("PPO, ent_coef 0", 0.5, 0.3, False, False),
    ]
    agents = pd.DataFrame(
        [
            {"entry": e, "step_size": x, "entropy": h, "diverged": d, "success": ok, "agent": i % 4, "iterations": 100}
            | {"trajectory": h / 2 if e == "REINFORCE" else float("nan"), "final_return_last": 4.0 if i == 1 else 9.0}
            for i, (e, x, h, d, ok) in enumerate(rows)
        ]
    ).assign(approximator="linear")
    lines = module.decade_table(agents, "linear")
    assert lines[0] == (
        "Softmax, tile coding, Adam, 4 agents per entry, the same step sizes and seeds, every agent run to 100 iterations."
        " Not run yet: PPO, ent_coef 0.01; PPO, ent_coef 0.1."
    )
    assert "| [1e-3, 1e-2) | 0.50 / 0.25 | 0.70 / n/a [1] |" in lines
    assert "| [1e-1, 1e0) | 0.00 / 0.00 | 0.30 / n/a |" in lines
    assert "| [1e-2, 1e-1) | n/a / n/a | n/a / n/a |" in lines
    assert lines[-2] == (
        "Reached the threshold (5) at some iteration and ended below it (the mean return of the last episodes, the"
        " study's final return): REINFORCE 1 of 3 (step sizes from 0.005 up to 0.005); PPO, ent_coef 0 0 of 2."
    )
    assert module.decade_table(agents, "mlp")[0].endswith(": not run yet.")
    path = module.draw_figure(agents, tmp_path / "figure5.png")
    assert path.stat().st_size > 10_000


def test_one_seed_gives_no_interval() -> None:
    """A comparison with one seed on a side prints no bootstrap interval (it would resample the other side only)."""
    import pandas as pd

    module = load_script("results")
    row = {
        "env_id": "Hopper-v5", "algo": "ppodice_02_chain", "difference": 294.0, "difference_low": 138.0,
        "difference_high": 501.0, "probability_of_improvement": 1.0, "mann_whitney_u": 5.0, "mann_whitney_p": 0.333,
        "mann_whitney_p_holm": 0.333, "smallest_possible_p": 0.333, "cohens_d": float("nan"),
    }  # fmt: skip
    one = module.comparison_lines(pd.DataFrame([{**row, "n_a": 1, "n_b": 5}]), "Hopper-v5")
    two = module.comparison_lines(pd.DataFrame([{**row, "n_a": 2, "n_b": 5}]), "Hopper-v5")
    assert "| 1 vs 5 | 294 (one seed: no interval) | 1.00 |" in one and "138" not in one
    assert "| 2 vs 5 | 294 [138, 501] | 1.00 |" in two


def test_chain_rule_panels_join_the_small_table_under_their_own_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The chain rule's panels (a folder of their own, with the joint panels' names) are compared with PPO under their
    own label: a copy of the joint estimate's committed panels there gives the joint estimate's numbers, line for line."""
    import shutil

    module = load_script("stepsize_ppo")
    results = tmp_path / "benchmarks" / "results"
    results.mkdir(parents=True)
    for sweep in module.SWEEPS:
        (results / sweep).symlink_to(REPO / "benchmarks" / "results" / sweep)
    joint = REPO / "benchmarks" / "results" / "stepsize_ppo_small" / "panels"
    for panel in ("ppodice-softmax-linear-adam", "ppodice-softmax-linear-sgd"):
        shutil.copytree(joint / panel, results / module.CHAIN_SWEEP / "panels" / panel)
    monkeypatch.setattr(module, "REPO", tmp_path)
    block = module.generated_block()
    joint_head, chain_head = (f"{label} against PPO on the same agents:" for label in module._PAIRED.values())
    assert joint_head in block and chain_head in block
    linear = block.split("Softmax on the 2 x 32 ReLU network")[0]
    joint_lines = linear.split(joint_head)[1].split(chain_head)[0].strip().splitlines()
    chain_lines = linear.split(chain_head)[1].strip().splitlines()
    assert len(joint_lines) == 2 and chain_lines[:2] == joint_lines
    assert "| PPODICE (chain rule) | Adam |" in linear and "| PPODICE (chain rule) | SGD |" in linear


def test_cliff_reads_entropy_and_the_regulariser_near_the_cliff_by_hand() -> None:
    """The entropy above the cliff and the near-cliff table, on agents and curves written by hand."""
    import math

    import pandas as pd

    module = load_script("cliff")
    log9 = math.log(9)
    ppo = pd.DataFrame(
        {
            "agent": [0, 1, 2, 3],
            "step_size": [0.1, 1.0, 10.0, 100.0],
            "final_entropy": [log9, 0.5 * log9, 0.0, 0.2 * log9],
            "panel": "ppo-softmax-linear-sgd",
        }
    )
    assert module.entropy_above_cliff(ppo, 10.0) == pytest.approx(0.1)  # agents 2 and 3: median of 0 and 0.2
    assert math.isnan(module.entropy_above_cliff(ppo, math.nan)) and math.isnan(module.entropy_above_cliff(ppo, 1e3))
    dice = ppo.assign(panel="ppodice-softmax-linear-sgd")
    rows = []
    # within half a decade of a cliff at 3, [0.95, 9.5), lies agent 1 alone
    for panel in ("ppo-softmax-linear-sgd", "ppodice-softmax-linear-sgd"):
        for agent, entropy in ((0, 0.9), (1, 0.6), (2, 0.3), (3, 0.1)):
            rows.append((agent, 1, entropy * log9, panel, 0.5 * agent, 0.01 if agent else 0.1))
            rows.append((agent, 2, entropy * log9, panel, math.nan, math.nan))  # the last iteration: no update after it
    curves = pd.DataFrame(rows, columns=["agent", "iteration", "entropy", "panel", "divergence", "dice_lambda"])
    lines = module.near_cliff_table(ppo, dice, curves, 3.0)
    assert "the 1 agents with step sizes in [0.95, 9.5)" in lines[0]
    assert lines[4] == "| 1 | 1 | 0.60 | 1 | 0.60 | 0.5 | 1.00 |"
    assert lines[5] == "| 2 | 1 | 0.60 | 1 | 0.60 | - | - |"  # NaN lambdas are not counted as off the floor
    lines = module.near_cliff_table(ppo, dice, curves, 10.0)  # [3.2, 32): agent 2 alone
    assert lines[4] == "| 1 | 1 | 0.30 | 1 | 0.30 | 1 | 1.00 |"
