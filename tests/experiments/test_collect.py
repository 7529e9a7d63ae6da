"""``collect``: what the harness reads from a run folder's files."""

from pathlib import Path

import pandas as pd

from sb3_ppodice.experiments.collect import _read_diagnostics

RUN = Path(__file__).resolve().parents[2] / "benchmarks/results/mujoco_v5/ppodice/Hopper-v5/b551560b8a/seed_0"


def test_the_last_update_flushed_after_training_keeps_its_timestep(tmp_path: Path) -> None:
    # SB3 dumps time/total_timesteps before each update: the last update's train/* values come in a row of their own
    (tmp_path / "progress.csv").write_text(
        "\n".join(["time/total_timesteps,train/disc_active_fraction,train/approx_kl", "1024,,", "2048,0.9,0.01", ",0.5,0.02"])
    )
    frame = _read_diagnostics(tmp_path)
    active = frame[frame["key"] == "train/disc_active_fraction"]
    assert active["timestep"].tolist() == [2048, 2048] and active["value"].tolist() == [0.9, 0.5]
    assert frame[frame["key"] == "train/approx_kl"]["value"].tolist() == [0.01, 0.02]


def test_a_committed_run_keeps_its_final_update() -> None:
    raw = pd.read_csv(RUN / "progress.csv")
    assert pd.isna(raw["time/total_timesteps"].iloc[-1])  # the layout this guards against
    frame = _read_diagnostics(RUN)
    active = frame[frame["key"] == "train/disc_active_fraction"]
    assert len(active) == raw["train/disc_active_fraction"].notna().sum()
    assert active["value"].iloc[-1] == raw["train/disc_active_fraction"].iloc[-1]
    assert active["timestep"].iloc[-1] == raw["time/total_timesteps"].max()


def test_a_one_seed_sweep_reports_no_interval() -> None:
    from sb3_ppodice.experiments import analysis
    from sb3_ppodice.experiments.collect import collect

    runs = collect(RUN.parents[4] / "bipedal_ppodice").runs  # one BipedalWalker run
    groups = analysis.group_table(runs, n_resamples=200)
    assert groups["eval_iqm"].notna().all() and groups["eval_iqm_low"].isna().all()
    ranking = analysis.reliability_ranking(groups, analysis.best_configs(groups))
    (text,) = analysis.answers(ranking, pd.DataFrame())
    assert "no CI: one seed" in text and "95 % CI" not in text
