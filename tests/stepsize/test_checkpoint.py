"""A step-size panel stopped halfway and resumed from its checkpoint ends with the numbers of one that ran through."""

import json

import numpy as np
import pytest
from stepsize_helpers import CASE_IDS, CASES, HASH, assert_same, case_config, saving_at, tiny_config, tiny_spec

from sb3_ppodice.experiments.cli import main
from sb3_ppodice.stepsize.batched.checkpoint import (
    CheckpointError,
    load_state,
    read_iteration,
    save_state,
)
from sb3_ppodice.stepsize.batched.dice_settings import DiceSettings
from sb3_ppodice.stepsize.batched.engine import PanelConfig, agent_seeds, train_panel
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.run import run_panel
from sb3_ppodice.stepsize.batched.store import checkpoint_path, load_panels, panel_folder


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_resumed_panel_equals_the_uninterrupted_one_bit_for_bit(tmp_path, case):
    _resumed_equals_uninterrupted(tmp_path, case_config(case))


def test_resumed_chain_rule_panel_equals_the_uninterrupted_one_bit_for_bit(tmp_path):
    """PPODICE with the chain rule: its state-only discriminators and lambdas resume like the joint estimate's."""
    policy = Policy("softmax", "linear", baseline=True)
    chain = DiceSettings(divergence_estimator="chain")
    _resumed_equals_uninterrupted(tmp_path, tiny_config(policy, "adam", algorithm="ppodice", max_iterations=4, dice=chain))


def _resumed_equals_uninterrupted(tmp_path, config: PanelConfig) -> None:
    optimizer = config.optimizer
    through = train_panel(config)
    path = tmp_path / "panel.npz"
    stop_at = 2
    train_panel(config, checkpoint=saving_at(path, stop_at))
    state = load_state(path, HASH)
    # the state is really halfway: agents still training, their iterations after it not recorded yet
    training = state.ids.numpy()
    assert state.iteration == stop_at and len(training) > 0
    assert np.isnan(state.curves["return"][stop_at:, training]).all()
    assert not np.isnan(state.curves["return"][:stop_at]).any()
    if optimizer == "sgd" and config.algorithm == "reinforce":  # the named case: some agents fast-forwarded by then
        assert (state.agents["frozen_at"] > 0).any()
    resumed = train_panel(config, resume=state, checkpoint=saving_at(tmp_path / "again.npz", stop_at + 1))
    assert_same(through, resumed)
    assert through.resumed_at == () and resumed.resumed_at == (stop_at,)
    # a checkpoint of a resumed run resumes too
    again = train_panel(config, resume=load_state(tmp_path / "again.npz", HASH))
    assert_same(through, again)
    assert again.resumed_at == (stop_at, stop_at + 1)


def test_checkpoint_of_other_settings_is_refused(tmp_path):
    config = tiny_config(Policy("softmax", "linear"), "adam")
    path = tmp_path / "panel.npz"
    train_panel(config, checkpoint=saving_at(path, 1))
    with pytest.raises(CheckpointError, match="taken for other settings"):
        load_state(path, "fedcba9876543210")
    state = load_state(path, HASH)
    other = PanelConfig(config.policy, "adam", config.step_sizes, agent_seeds(6, 6), n_episodes=4, max_iterations=8)
    with pytest.raises(ValueError, match="not one of this panel"):
        train_panel(other, resume=state)
    # damaged files: not a zip, empty, cut short
    whole = path.read_bytes()
    for name, content in (("junk", b"not a checkpoint"), ("empty", b""), ("cut", whole[: len(whole) // 2])):
        (tmp_path / f"{name}.npz").write_bytes(content)
        with pytest.raises(CheckpointError, match="cannot read the checkpoint"):
            load_state(tmp_path / f"{name}.npz", HASH)
        assert read_iteration(tmp_path / f"{name}.npz", HASH) is None
    assert read_iteration(path, HASH) == 1 and read_iteration(path, "fedcba9876543210") is None


def test_a_stopped_sweep_resumes_its_panel_from_the_checkpoint(tmp_path, capfd):
    spec_path, spec = tiny_spec(tmp_path)
    (panel,) = spec.panels
    through, stopped = tmp_path / "through", tmp_path / "stopped"
    run_panel(spec, panel, through, every_s=0.0)  # a checkpoint after every iteration
    assert not checkpoint_path(through, panel).exists()  # deleted once the panel is written
    assert not list((through / "checkpoints").iterdir())  # no temporary file left either
    # a sweep stopped after iteration 3: its checkpoint is all that is left of the panel
    path = checkpoint_path(stopped, panel)
    train_panel(spec.panel_config(panel), checkpoint=saving_at(path, 3))
    save_state(path, load_state(path, HASH), spec.panel_hash(panel))  # the runner's hash, as run_panel writes it
    assert main(["sweep", "run", str(spec_path), "--out", str(stopped), "--dry-run"]) == 0
    assert "(resumes at iteration 4 of 6, from its checkpoint)" in capfd.readouterr().out
    assert main(["sweep", "run", str(spec_path), "--out", str(stopped), "--no-report"]) == 0
    assert "resuming at iteration 4" in capfd.readouterr().out
    assert not path.exists()
    info = json.loads((panel_folder(stopped, panel) / "panel.json").read_text())
    assert info["resumed_at"] == [3] and "resumed_at" not in json.loads(
        (panel_folder(through, panel) / "panel.json").read_text()
    )
    a, b = load_panels(through)[0], load_panels(stopped)[0]
    assert a.drop(columns="panel").equals(b.drop(columns="panel"))
    # a checkpoint of other settings is not used: the panel starts over, with the same results
    train_panel(spec.panel_config(panel), checkpoint=saving_at(path, 3))  # hash HASH, not the spec's
    (panel_folder(stopped, panel) / "panel.json").unlink()
    assert main(["sweep", "run", str(spec_path), "--out", str(stopped), "--no-report"]) == 0
    assert "starting over" in capfd.readouterr().out
    assert load_panels(stopped)[0].drop(columns="panel").equals(a.drop(columns="panel"))
