"""
The step-size study's final-return protocol on the batched engine: no early stop, every agent to the cap, the mean
of its last episodes' returns. Oracles: the first success and its iteration equal the early-stopping run's, each
agent's curve equals the early-stopping run's up to its stop, and the final return is recomputed from the curve.
"""

import math

import numpy as np
import pytest
from stepsize_helpers import tiny_config, tiny_spec

from sb3_ppodice.stepsize.batched.engine import train_panel
from sb3_ppodice.stepsize.batched.policies import Policy


@pytest.mark.parametrize("optimizer", ["sgd", "rmsprop", "adam"])
def test_final_return_runs_to_the_cap_and_keeps_the_first_success(optimizer: str) -> None:
    settings = {"max_iterations": 30, "threshold": 0.0, "final_episodes": 10}  # 4 episodes per iteration: 3 iterations
    early = train_panel(tiny_config(Policy("softmax", "linear"), optimizer, **settings))
    final = train_panel(tiny_config(Policy("softmax", "linear"), optimizer, stop_at_threshold=False, **settings))
    assert early.agents["success"].any() and not early.agents["success"].all()  # the case is not trivial
    assert np.array_equal(final.agents["success"], early.agents["success"])
    assert np.array_equal(final.agents["iterations"], early.agents["iterations"])
    assert "final_return_last" not in early.agents
    for agent, stop in enumerate(early.agents["iterations"]):
        assert np.array_equal(final.curves["return"][:stop, agent], early.curves["return"][:stop, agent])
        assert not np.isnan(final.curves["return"][:, agent]).any()  # ran (or was fast-forwarded) to the cap
    k = math.ceil(10 / 4)
    expected = final.curves["return"][-k:].astype(np.float64).mean(axis=0)
    np.testing.assert_array_equal(final.agents["final_return_last"], expected)
    # the agents that stopped early in the first run trained on in the second
    assert final.agent_steps > early.agent_steps


def test_the_mode_is_a_spec_key_and_changes_only_its_own_hashes(tmp_path) -> None:
    _, plain = tiny_spec(tmp_path)
    _, final = tiny_spec(tmp_path, final_return=True, final_episodes=8)
    (panel,) = plain.panels
    assert plain.panel_hash(panel) != final.panel_hash(panel)
    config = final.panel_config(panel)
    assert config.stop_at_threshold is False and config.final_episodes == 8 and config.final_iterations == 2
    assert plain.panel_config(panel).stop_at_threshold is True


def test_rmsprop_settings_change_only_rmsprop_hashes(tmp_path) -> None:
    _, adam = tiny_spec(tmp_path)
    _, adam_beta = tiny_spec(tmp_path, rmsprop_beta=0.2)
    assert adam.panel_hash(adam.panels[0]) == adam_beta.panel_hash(adam_beta.panels[0])
    _, study = tiny_spec(tmp_path, optimizers=["rmsprop"])
    _, legacy = tiny_spec(tmp_path, optimizers=["rmsprop"], rmsprop_beta=0.01)
    assert study.panel_hash(study.panels[0]) != legacy.panel_hash(legacy.panels[0])
    assert study.panel_config(study.panels[0]).rmsprop_beta == 0.05


def test_a_final_return_sweep_reports_the_studys_bottom_row(tmp_path) -> None:
    import pandas as pd

    from sb3_ppodice.experiments import cli

    path, _ = tiny_spec(tmp_path, final_return=True, final_episodes=8, policies=["softmax"], approximators=["linear"])
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    agents = pd.read_parquet(next(out.glob("panels/*/agents.parquet")))
    assert agents["final_return_last"].notna().all()
    report = (out / "report.md").read_text()
    assert "Final-return protocol" in report and "bottom row" in report
    assert (out / "figures" / "final_return_last.png").is_file()


def test_ppo_entropy_coefficient_is_a_spec_key(tmp_path) -> None:
    from sb3_ppodice.experiments.spec import SpecError

    _, zero = tiny_spec(tmp_path, algorithms=["ppo"])
    _, bonus = tiny_spec(tmp_path, algorithms=["ppo"], ent_coef=0.01)
    assert zero.panel_hash(zero.panels[0]) != bonus.panel_hash(bonus.panels[0])
    assert bonus.panel_config(bonus.panels[0]).ppo.ent_coef == 0.01
    with pytest.raises(SpecError, match=r"study\.ent_coef"):
        tiny_spec(tmp_path, algorithms=["ppo"], policies=["squashed_gaussian"], ent_coef=0.01)
    with pytest.raises(SpecError, match=r"study\.ent_coef"):
        tiny_spec(tmp_path, ent_coef=0.01)  # REINFORCE only: no PPO to take the bonus


def test_a_divergence_after_the_first_success_keeps_its_iteration() -> None:
    """The squashed Gaussian at large steps succeeds, trains on, and may diverge: its first success stays."""
    settings = {"max_iterations": 30, "threshold": 0.0, "final_episodes": 8}
    policy = Policy("squashed_gaussian", "linear")
    early = train_panel(tiny_config(policy, "sgd", **settings))
    final = train_panel(tiny_config(policy, "sgd", stop_at_threshold=False, **settings))
    assert (final.agents["diverged"] & final.agents["success"]).any()  # the case this test is for
    assert np.array_equal(final.agents["success"], early.agents["success"])
    assert np.array_equal(
        final.agents["iterations"][early.agents["success"]], early.agents["iterations"][early.agents["success"]]
    )
    assert np.isnan(final.agents["final_return_last"][final.agents["diverged"]]).all()
    assert not np.isnan(final.agents["final_return_last"][~final.agents["diverged"]]).any()


def _halfway(tmp_path):
    """A final-return panel run whole, and its state saved after iteration 10 (some agents frozen by then)."""
    from stepsize_helpers import HASH, saving_at

    from sb3_ppodice.stepsize.batched.checkpoint import load_state

    config = tiny_config(Policy("softmax", "linear"), "sgd", max_iterations=30, threshold=0.0, stop_at_threshold=False)
    whole = train_panel(config)
    path = tmp_path / "panel.npz"
    train_panel(config, checkpoint=saving_at(path, 10))
    return config, whole, load_state(path, HASH)


def test_final_return_survives_checkpoints_and_shards(tmp_path) -> None:
    from stepsize_helpers import assert_same

    from sb3_ppodice.stepsize.batched.shards import merge_results, result_of, split_state

    config, whole, state = _halfway(tmp_path)
    assert len(state.ids) < 6  # some agents froze before the split: 6 shards leave some without training agents
    parts = split_state(state, 6)
    merged = merge_results([train_panel(config, resume=part) if len(part.ids) else result_of(part) for part in parts])
    assert_same(whole, merged)
    assert not np.isnan(merged.agents["final_return_last"]).any()


def test_the_committed_panels_keep_their_hashes() -> None:
    """The RMSprop, final-return and entropy keys entered the hash only where they change a panel: every committed
    panel still matches its folder's spec, so committed sweeps resume instead of rerunning."""
    import json
    from pathlib import Path

    from sb3_ppodice.stepsize.batched.spec import load_batched_spec

    results = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
    checked = 0
    for folder in sorted(results.glob("stepsize_*")):
        if not (folder / "panels").is_dir():
            continue
        spec = load_batched_spec(folder / "sweep.yml")
        for panel in spec.panels:
            info = folder / "panels" / panel.name / "panel.json"
            if info.is_file():
                assert json.loads(info.read_text())["hash"] == spec.panel_hash(panel), (folder.name, panel.name)
                checked += 1
    assert checked >= 20


def test_a_checkpoint_without_final_returns_is_completed_on_resume(tmp_path) -> None:
    """A state whose left agents have no final return yet (saved before they were taken as agents left) gets them."""
    config, whole, state = _halfway(tmp_path)
    left = np.setdiff1d(np.arange(6), state.ids.numpy())
    assert len(left)
    state.agents["final_return_last"][left] = np.nan  # as the first version of the mode saved them
    resumed = train_panel(config, resume=state)
    np.testing.assert_array_equal(resumed.agents["final_return_last"], whole.agents["final_return_last"])


def test_reinforce_merges_the_optimizer_settings() -> None:
    from sb3_ppodice.stepsize.reinforce import REINFORCE

    def kwargs(**given):
        model = REINFORCE("MlpPolicy", "CartPole-v1", seed=0, **given)
        return model.policy.optimizer.defaults

    assert kwargs(optimizer="rmsprop")["alpha"] == 0.95
    assert kwargs(optimizer="rmsprop", optimizer_kwargs={"alpha": 0.99})["alpha"] == 0.99
    assert kwargs(optimizer="sgd", policy_kwargs={"optimizer_kwargs": {"momentum": 0.5}})["momentum"] == 0.5
    assert kwargs(optimizer="adam", policy_kwargs={"optimizer_kwargs": None})["eps"] == 1e-5
