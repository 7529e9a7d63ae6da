"""A step-size panel split into shards (its agents trained in separate batches) ends with the numbers of one trained whole."""

import json

import numpy as np
import pytest
from stepsize_helpers import CASE_IDS, CASES, HASH, assert_same, case_config, saving_at, tiny_config, tiny_spec

from sb3_ppodice.experiments.cli import main
from sb3_ppodice.stepsize.batched.checkpoint import load_state, save_state
from sb3_ppodice.stepsize.batched.engine import PanelConfig, PanelResult, agent_seeds, start_state, train_panel
from sb3_ppodice.stepsize.batched.plan import shard_plan
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.run import prepare_shards, run_shard, shard_iterations
from sb3_ppodice.stepsize.batched.shards import (
    ShardError,
    load_result,
    merge_results,
    owned,
    result_of,
    save_result,
    split_state,
)
from sb3_ppodice.stepsize.batched.store import (
    checkpoint_path,
    load_panels,
    panel_folder,
    shard_counts,
    shard_paths,
)


def _train_shards(config: PanelConfig, state, n_shards: int) -> PanelResult:
    parts = split_state(state, n_shards)
    return merge_results([train_panel(config, resume=part) if len(part.ids) else result_of(part) for part in parts])


def test_owned_partitions_the_agents():
    for n_shards in (1, 2, 3, 7):
        mine = np.concatenate([owned(6, shard, n_shards) for shard in range(n_shards)])
        assert sorted(mine.tolist()) == list(range(6))


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_a_panel_in_shards_equals_the_whole_panel_bit_for_bit(tmp_path, case):
    config = case_config(case)
    optimizer = config.optimizer
    whole = train_panel(config)
    assert whole.shards == 1
    # split before the first iteration; 7 shards for 6 agents leaves one shard with none
    for n_shards in (2, 3, 7):
        merged = _train_shards(config, start_state(config), n_shards)
        assert_same(whole, merged)
        assert merged.shards == n_shards and merged.resumed_at == ()
    # split a checkpoint taken halfway: agents that left before it are in every shard's table, and must stay right
    path = tmp_path / "panel.npz"
    train_panel(config, checkpoint=saving_at(path, 2))
    state = load_state(path, HASH)
    if optimizer == "sgd" and config.algorithm == "reinforce":  # the case named: some agents left by then
        assert (state.agents["frozen_at"] > 0).any() and len(state.ids) < 6
    merged = _train_shards(config, state, 2)
    assert_same(whole, merged)
    assert merged.resumed_at == (2,)


def test_splitting_leaves_the_state_unchanged_and_wrong_merges_are_refused():
    config = tiny_config(Policy("softmax", "mlp"), "rmsprop")
    state = start_state(config)
    before = {key: value.clone() for key, value in state.params.items()}
    parts = split_state(state, 2)
    assert all(th_equal(before[key], state.params[key]) for key in before) and len(state.ids) == 6
    assert [part.ids.tolist() for part in parts] == [[0, 2, 4], [1, 3, 5]]
    assert [part.agent_steps for part in parts] == [0, 0]
    with pytest.raises(ValueError, match="n_shards=0"):
        split_state(state, 0)
    other = tiny_config(Policy("softmax", "mlp"), "rmsprop")
    other_result = train_panel(
        PanelConfig(other.policy, "rmsprop", other.step_sizes, agent_seeds(6, 6), n_episodes=4, max_iterations=2)
    )
    mine = train_panel(PanelConfig(config.policy, "rmsprop", config.step_sizes, config.seeds, n_episodes=4, max_iterations=2))
    with pytest.raises(ShardError, match="not of one panel"):
        merge_results([mine, other_result])
    with pytest.raises(ShardError, match="no shard results"):
        merge_results([])
    with pytest.raises(ValueError, match="still training"):
        result_of(parts[0])


def th_equal(a, b) -> bool:
    return bool((a == b).all())


def test_shard_result_file_round_trip_and_refusals(tmp_path):
    config = tiny_config(Policy("softmax", "linear"), "sgd", max_iterations=3)
    result = train_panel(config)
    path = save_result(tmp_path / "r.done.npz", result, HASH)
    assert_same(result, load_result(path, HASH))
    with pytest.raises(ShardError, match="other settings"):
        load_result(path, "fedcba9876543210")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(ShardError, match="cannot read"):
        load_result(tmp_path / "junk.npz", HASH)
    save_state(tmp_path / "state.npz", start_state(config), HASH)  # a checkpoint is not a shard result
    with pytest.raises(ShardError, match="not a shard result"):
        load_result(tmp_path / "state.npz", HASH)


def _same_folders(a, b) -> None:
    """The same agents, curves and counters in two sweep folders (the panel.json of a split panel also has shards)."""
    for x, y in zip(load_panels(a)[:2], load_panels(b)[:2], strict=True):
        assert x.drop(columns="panel").equals(y.drop(columns="panel"))
    for folder_a, folder_b in zip(sorted((a / "panels").iterdir()), sorted((b / "panels").iterdir()), strict=True):
        info_a, info_b = (json.loads((folder / "panel.json").read_text()) for folder in (folder_a, folder_b))
        for key in ("hash", "agent_steps", "agent_steps_fast_forwarded", "iterations_run"):
            assert info_a[key] == info_b[key], key


def test_a_sweep_splits_its_last_panel_across_workers_and_resumes_the_shards(tmp_path, capfd):
    spec_path, spec = tiny_spec(tmp_path)
    (panel,) = spec.panels
    one, two, stopped = tmp_path / "one", tmp_path / "two", tmp_path / "stopped"
    assert main(["sweep", "run", str(spec_path), "--out", str(one), "--workers", "1", "--no-report"]) == 0
    assert main(["sweep", "run", str(spec_path), "--out", str(one), "--dry-run", "--workers", "2"]) == 0  # none left
    assert "split into shards" not in capfd.readouterr().out
    assert main(["sweep", "run", str(spec_path), "--out", str(two), "--dry-run", "--workers", "2"]) == 0
    assert f"split into shards that train side by side (same results): {panel.name} in 2" in capfd.readouterr().out
    assert main(["sweep", "run", str(spec_path), "--out", str(two), "--workers", "2", "--no-report"]) == 0
    assert "in 2 shards" in capfd.readouterr().out
    info = json.loads((panel_folder(two, panel) / "panel.json").read_text())
    assert info["shards"] == 2 and "shards" not in json.loads((panel_folder(one, panel) / "panel.json").read_text())
    assert not list((two / "checkpoints").iterdir())  # every shard file deleted once the panel is written
    _same_folders(one, two)
    # a sweep stopped with shard 1 finished and shard 2 at its checkpoint after iteration 3
    config = spec.panel_config(panel)
    path = checkpoint_path(stopped, panel)
    train_panel(config, checkpoint=saving_at(path, 3, spec.panel_hash(panel)))
    assert prepare_shards(spec, panel, stopped, 2) == 2
    assert path.exists()  # the split point is kept until the shards are merged
    run_shard(spec, panel, stopped, 0, 2)
    assert shard_iterations(stopped, spec, panel) == [None, 3]
    assert main(["sweep", "run", str(spec_path), "--out", str(stopped), "--dry-run", "--workers", "1"]) == 0
    assert "(resumes in 2 shards, at iterations finished, 4 of 6)" in capfd.readouterr().out
    # with one worker now, the shards stay as they are and run one after the other
    assert main(["sweep", "run", str(spec_path), "--out", str(stopped), "--workers", "1", "--no-report"]) == 0
    assert "resuming at iteration 4" in capfd.readouterr().out
    info = json.loads((panel_folder(stopped, panel) / "panel.json").read_text())
    assert info["shards"] == 2 and info["resumed_at"] == [3]
    _same_folders(one, stopped)
    assert not list((stopped / "checkpoints").iterdir())  # shard files and the split point are gone


def test_lost_or_damaged_shard_files_are_rebuilt_from_the_split_point(tmp_path, capfd):
    spec_path, spec = tiny_spec(tmp_path)
    (panel,) = spec.panels
    one, out = tmp_path / "one", tmp_path / "out"
    assert main(["sweep", "run", str(spec_path), "--out", str(one), "--workers", "1", "--no-report"]) == 0
    path = checkpoint_path(out, panel)
    train_panel(spec.panel_config(panel), checkpoint=saving_at(path, 2, spec.panel_hash(panel)))
    assert prepare_shards(spec, panel, out, 3) == 3
    run_shard(spec, panel, out, 0, 3)  # finished
    run_shard(spec, panel, out, 1, 3)  # finished, then its result damaged
    shard_paths(out, panel, 1, 3)[1].write_bytes(b"damaged")
    shard_paths(out, panel, 2, 3)[0].unlink()  # a lost checkpoint
    save_state(shard_paths(out, panel, 0, 2)[0], load_state(path, spec.panel_hash(panel)), spec.panel_hash(panel))
    assert shard_counts(out, panel) == [2, 3]  # a stray file of another count: the larger set is kept
    assert main(["sweep", "run", str(spec_path), "--out", str(out), "--dry-run", "--workers", "2"]) == 0
    assert "(resumes in 3 shards, at iterations finished, finished, from the split point of 6)" in capfd.readouterr().out
    assert main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--no-report"]) == 0
    output = capfd.readouterr().out
    assert "shard 2 of 3 unusable" in output and "shard 3 of 3 unusable" in output and "shard 1 of 3 unusable" not in output
    _same_folders(one, out)
    assert not list((out / "checkpoints").iterdir())
    # a shard lost together with its split point: the panel starts over, from a start saved as its split point
    again = tmp_path / "again"
    assert prepare_shards(spec, panel, again, 2) == 2 and checkpoint_path(again, panel).exists()
    assert shard_iterations(again, spec, panel) == [0, 0]
    run_shard(spec, panel, again, 0, 2)
    shard_paths(again, panel, 1, 2)[0].unlink()
    checkpoint_path(again, panel).unlink()
    assert main(["sweep", "run", str(spec_path), "--out", str(again), "--workers", "1", "--no-report"]) == 0
    assert "split point is lost: the panel starts over" in capfd.readouterr().out
    _same_folders(one, again)
    # files a stop left behind after its panel was written are deleted by the next run
    stray = shard_paths(out, panel, 0, 2)[1]
    save_result(stray, train_panel(spec.panel_config(panel)), spec.panel_hash(panel))
    assert main(["sweep", "run", str(spec_path), "--out", str(out), "--workers", "2", "--no-report"]) == 0
    assert not stray.exists()


def test_the_shard_plan_deals_out_the_workers(tmp_path):
    _, spec = tiny_spec(tmp_path, optimizers=["sgd", "adam"])
    first, second = spec.panels
    assert shard_plan(spec, tmp_path, [first, second], 2) == {first.name: 1, second.name: 1}
    assert shard_plan(spec, tmp_path, [first, second], 3) == {first.name: 2, second.name: 1}
    assert shard_plan(spec, tmp_path, [second], 4) == {second.name: 4}
    prepare_shards(spec, second, tmp_path, 3)  # a panel already in shards keeps their count
    assert shard_plan(spec, tmp_path, [first, second], 2) == {first.name: 1, second.name: 3}
