"""Mid-run checkpoints (``checkpoint_freq``): a run interrupted after a checkpoint resumes from it, holding at the
boundary exactly the state of an uninterrupted run, and its files read as one run."""

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch as th
from experiments_helpers import write_spec

from sb3_ppodice import PPODICE
from sb3_ppodice.experiments import checkpoint
from sb3_ppodice.experiments.collect import read_eval_curve, read_monitor_curve
from sb3_ppodice.experiments.integration import estimate_seconds
from sb3_ppodice.experiments.layout import CHECKPOINT_POINTER, empty_run_folder, latest_checkpoint
from sb3_ppodice.experiments.plan import SpecError, expand, load_spec
from sb3_ppodice.experiments.train import train_one

N, FREQ, CRASH = 2048, 768, 1280  # 8 envs x 32 steps = 256 per rollout: checkpoints at 768 and 1536


def _spec(tmp_path, **changes):
    """The checkpointed one-run spec of these tests."""
    settings = {
        "n_timesteps": N,
        "seeds": [0],
        "evaluation": {"freq": 512, "n_episodes": 2},
        "diagnostics": True,
        "checkpoint_freq": FREQ,
        # frame stacking puts VecNormalize below the outermost wrapper: its statistics must still be restored
        "algorithms": {"ppodice": {"hyperparams": {"normalize": True, "frame_stack": 2}}},
    }
    return write_spec(tmp_path, **{**settings, **changes})


def _run(tmp_path, **changes):
    (run,) = expand(load_spec(_spec(tmp_path, **changes)))
    return run


def _probe(monkeypatch):
    """Record, at each rollout start after the checkpoint callback ran, the state a resumed run must equal."""
    seen: dict[int, dict] = {}
    original = checkpoint.CheckpointCallback._on_rollout_start

    def probed(self):
        restoring = self._state is not None
        original(self)
        model = self.model
        if restoring or (model.num_timesteps == FREQ and model.num_timesteps not in seen):
            evaluation = next(c for c in self.others if type(c).__name__ == "EvalCallback")
            seen[int(model.num_timesteps)] = {
                "torch": th.get_rng_state().clone(),
                "numpy": np.random.get_state()[1].copy(),
                "params": th.cat([p.detach().flatten() for p in model.policy.parameters()]).clone(),
                "disc": th.cat([p.detach().flatten() for p in model.discriminator.parameters()]).clone(),
                "adam": {k: v.clone() for k, v in model.policy.optimizer.state_dict()["state"][0].items()},
                "obs_mean": model.get_vec_normalize_env().obs_rms.mean.copy(),
                "ep_info": [(e["r"], e["l"]) for e in model.ep_info_buffer],  # "t" is wall time
                "pending": {k: v for k, v in model.logger.name_to_value.items()},
                "n_updates": model._n_updates,
                "eval_calls": evaluation.n_calls,
                "eval_steps": list(evaluation.evaluations_timesteps),
                "dice_rng": model._dice_generator.get_state().clone(),
                "initial_states": [x.copy() for x in model.rollout_buffer._initial_states],
            }

    monkeypatch.setattr(checkpoint.CheckpointCallback, "_on_rollout_start", probed)
    return seen


def _crash_after(monkeypatch, timesteps):
    original = PPODICE.train

    def train(self):
        if self.num_timesteps >= timesteps:
            raise KeyboardInterrupt("stopped mid-run")
        original(self)

    monkeypatch.setattr(PPODICE, "train", train)


def _same(a, b):
    if isinstance(a, th.Tensor):
        return th.equal(a, b)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


_TIME = ("time/fps", "time/time_elapsed", "time/iterations")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """An uninterrupted run, and the same run stopped after its first checkpoint, then resumed as the runner does."""
    tmp = tmp_path_factory.mktemp("checkpoint")
    with pytest.MonkeyPatch.context() as patch:
        run = _run(tmp)
        seen_full = _probe(patch)
        full = train_one(run, tmp / "full")
    with pytest.MonkeyPatch.context() as patch:
        with pytest.raises(KeyboardInterrupt):
            _crash_after(patch, CRASH)
            train_one(run, tmp / "stopped")
    shutil.copytree(tmp / "stopped", tmp / "stopped_copy")
    kept = empty_run_folder(tmp / "stopped", run, keep=())
    with pytest.MonkeyPatch.context() as patch:
        seen_resumed = _probe(patch)
        resumed = train_one(run, tmp / "stopped")
    return {"run": run, "tmp": tmp, "full": full, "resumed": resumed, "kept": kept, "seen": (seen_full, seen_resumed)}


def test_stopped_run_keeps_its_checkpoint(runs):
    copy = runs["tmp"] / "stopped_copy"
    found = latest_checkpoint(copy, runs["run"].run_id)
    assert found is not None and found.timesteps == FREQ and found.segment == 0
    assert runs["kept"] is not None and runs["kept"].timesteps == FREQ
    # the interrupted process wrote past the boundary; those rows are not the resumed run's
    assert pd.read_csv(copy / "progress.csv")["time/total_timesteps"].max() > FREQ


def test_resumed_state_at_the_boundary_equals_the_uninterrupted_run(runs):
    seen_full, seen_resumed = runs["seen"]
    assert set(seen_resumed) == {FREQ}, "the resumed segment restores at its first rollout start, at the checkpoint"
    full, resumed = seen_full[FREQ], seen_resumed[FREQ]
    for key in full:
        assert _same(full[key], resumed[key]), key


def test_resumed_run_reads_as_one_run(runs):
    tmp, summary = runs["tmp"], runs["resumed"]
    full, stopped = tmp / "full", tmp / "stopped"
    assert summary["timesteps"] == N and summary["resumed_from"] == [FREQ]
    assert "resumed_from" not in runs["full"]
    for folder in (full, stopped):  # finished: no checkpoint left behind (model zips are not results)
        assert not (folder / CHECKPOINT_POINTER).exists() and not list(folder.glob("checkpoint-*"))
    a, b = (pd.read_csv(f / "progress.csv").fillna(-1.0) for f in (full, stopped))  # a row without a column: -1
    assert a["time/total_timesteps"].tolist() == b["time/total_timesteps"].tolist()
    assert a["train/n_updates"].tolist() == b["train/n_updates"].tolist()
    assert a["train/learning_rate"].tolist() == b["train/learning_rate"].tolist()
    before = a["time/total_timesteps"].between(0, FREQ)  # the last row (written at the end) has no timesteps
    columns = [c for c in a.columns if c not in _TIME]
    pd.testing.assert_frame_equal(a.loc[before, columns], b.loc[before, columns])
    da, db = pd.read_csv(full / "diagnostics.csv"), pd.read_csv(stopped / "diagnostics.csv")
    assert da["timesteps"].tolist() == db["timesteps"].tolist()
    pd.testing.assert_frame_equal(da[da["timesteps"] <= FREQ], db[db["timesteps"] <= FREQ])
    ea, eb = read_eval_curve(full / "evaluations.npz"), read_eval_curve(stopped / "evaluations.npz")
    assert ea[0].tolist() == eb[0].tolist() == [512, 1024, 1536, 2048]
    assert ea[1][0] == eb[1][0]  # before the boundary: the same evaluation
    assert (stopped / "monitor" / f"from_{FREQ}").is_dir() and not list((full / "monitor").glob("from_*"))
    n_first = 0
    for path in sorted((stopped / "monitor").glob("*.monitor.csv")):  # segment 0, per env: the same first episodes
        mine = pd.read_csv(path, skiprows=1)[["r", "l"]]
        theirs = pd.read_csv(full / "monitor" / path.name, skiprows=1)[["r", "l"]]
        pd.testing.assert_frame_equal(mine, theirs.iloc[: len(mine)])
        n_first += len(mine)
    tb, rb = read_monitor_curve(stopped / "monitor")
    assert 0 < n_first < len(rb)
    assert tb[n_first - 1] <= FREQ < tb[n_first]  # the resumed episodes count on from the boundary
    assert tb[-1] <= N and np.all(np.diff(tb) > 0)


def test_resume_is_deterministic(runs, tmp_path):
    """Resuming the same stopped folder twice gives the same run (the continuation is seeded, not lucky), also
    from a copy of the folder elsewhere: what it writes goes to its own folder, not to the one that saved it."""
    run = runs["run"]
    folder = tmp_path / "again"
    shutil.copytree(runs["tmp"] / "stopped_copy", folder)
    empty_run_folder(folder, run, keep=())
    train_one(run, folder)
    a, b = (pd.read_csv(f / "progress.csv") for f in (runs["tmp"] / "stopped", folder))
    columns = [c for c in a.columns if c not in _TIME]
    pd.testing.assert_frame_equal(a[columns], b[columns])
    ea, eb = read_eval_curve(runs["tmp"] / "stopped" / "evaluations.npz"), read_eval_curve(folder / "evaluations.npz")
    assert ea[0].tolist() == eb[0].tolist() == [512, 1024, 1536, 2048] and ea[1].tolist() == eb[1].tolist()


def test_a_folder_of_another_run_or_without_checkpoints_starts_over(runs, tmp_path):
    run = runs["run"]
    for name, other in (("other", replace(run, config_hash="0123456789")), ("off", replace(run, checkpoint_freq=0))):
        folder = tmp_path / name
        shutil.copytree(runs["tmp"] / "stopped_copy", folder)
        assert empty_run_folder(folder, other, keep=()) is None
        assert not list(folder.iterdir())


def test_checkpoint_freq_is_not_part_of_the_run_id(tmp_path):
    with_checkpoints = _run(tmp_path)
    (plain,) = expand(load_spec(_spec(tmp_path, name="plain", checkpoint_freq=None)))
    assert plain.run_id == with_checkpoints.run_id and with_checkpoints.checkpoint_freq == FREQ
    assert "checkpoint_freq" not in plain.to_dict() and with_checkpoints.to_dict()["checkpoint_freq"] == FREQ


@pytest.mark.parametrize("value", [0, -5, 1.5, "often"])
def test_checkpoint_freq_must_be_a_positive_count(tmp_path, value):
    with pytest.raises(SpecError, match="checkpoint_freq"):
        load_spec(write_spec(tmp_path, checkpoint_freq=value))


def test_read_monitor_curve_puts_segments_in_order(tmp_path):
    """Each segment's clock restarts, and its episodes count on from its boundary (those running there were lost):
    segment ``from_100``'s early times still come after segment 0's episodes, and before ``from_1000``'s."""
    header = '#{"t_start": 0.0, "env_id": "x"}\n'
    monitor = tmp_path / "monitor"
    (monitor / "from_100").mkdir(parents=True)
    (monitor / "from_1000").mkdir()
    (monitor / "0.monitor.csv").write_text(header + "r,l,t\n1,10,5.0\n2,10,9.0\n")
    (monitor / "from_100" / "0.monitor.csv").write_text(header + "r,l,t\n3,10,0.5\n")
    (monitor / "from_1000" / "0.monitor.csv").write_text(header + "r,l,t\n5,10,0.1\n")
    (monitor / "from_100" / "1.monitor.csv").write_text(header + "r,l,t\n4,10,0.7\n")
    timesteps, returns = read_monitor_curve(monitor)
    assert returns.tolist() == [1, 2, 3, 4, 5] and timesteps.tolist() == [10, 20, 110, 120, 1010]


def test_a_cut_short_checkpoint_is_not_resumed(runs, tmp_path):
    """A model zip cut short (a power cut before it reached the disk) makes the run start over, not fail forever."""
    run, folder = runs["run"], tmp_path / "cut"
    shutil.copytree(runs["tmp"] / "stopped_copy", folder)
    kept = latest_checkpoint(folder, run.run_id)
    assert kept is not None
    data = (kept.path / "model.zip").read_bytes()
    (kept.path / "model.zip").write_bytes(data[: len(data) // 2])
    assert latest_checkpoint(folder, run.run_id) is None


def test_checkpoint_freq_is_refused_for_a_study(tmp_path):
    import yaml

    spec = yaml.safe_load((Path(__file__).resolve().parents[2] / "sb3_ppodice" / "sweeps" / "stepsize_small.yml").read_text())
    path = tmp_path / "study.yml"
    path.write_text(yaml.safe_dump({**spec, "checkpoint_freq": 1000}))
    with pytest.raises(SpecError, match=r"checkpoint_freq.*only for kind 'sweep'.*stepsize_study"):
        load_spec(path)


def test_dry_run_names_the_runs_that_resume_from_a_checkpoint(runs, tmp_path, capsys):
    from sb3_ppodice.experiments.cli import main

    run, spec = runs["run"], _spec(tmp_path)
    out = tmp_path / "out"
    shutil.copytree(runs["tmp"] / "stopped_copy", out / run.run_id)
    assert main(["sweep", "run", str(spec), "--out", str(out), "--dry-run", "--workers", "1"]) == 0
    text = capsys.readouterr().out
    assert f"{run.run_id}: resumes from its checkpoint at 768 of 2,048 timesteps" in text
    # the time left counts only the 1,280 timesteps after the checkpoint
    full = estimate_seconds(run.algo_class, run.env_id, run.n_timesteps, run.evaluation)
    assert f"left: 1 runs, about {full * (2048 - 768) / 2048:.0f} s with 1 worker(s)" in text
    assert "1 resume from a checkpoint and count only the timesteps after it" in text
    assert (out / run.run_id / CHECKPOINT_POINTER).is_file()  # a dry run writes and removes nothing
