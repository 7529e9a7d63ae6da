"""Diagnostics callbacks on real (small) training runs, with scripted oracles."""

import copy
import math
import warnings
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from scipy import stats
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import IdentityEnvMultiBinary, IdentityEnvMultiDiscrete, SimpleMultiObsEnv
from stable_baselines3.common.logger import KVWriter, Logger, configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_ppodice import PPODICE
from sb3_ppodice.common import (
    EntropyCollapseCallback,
    EntropyCollapseDetector,
    EntropyCollapseWarning,
    PolicyDiagnosticsCallback,
    StopTrainingOnRewardLowerBound,
    UpdateDiagnostics,
    reward_lower_bound,
)
from sb3_ppodice.stepsize.policies import SquashedGaussianActorCriticPolicy

th.set_num_threads(1)

N_ENVS, N_STEPS, N_ITERATIONS = 2, 32, 3
ROLLOUT = N_ENVS * N_STEPS
KEYS = ["kl_mean", "kl_max", "entropy", "discretized_entropy", "discretized_entropy_normalized", "timesteps", "iteration"]


def _make(algo: type[BaseAlgorithm], env_id: str, seed: int = 0, **kwargs: Any) -> BaseAlgorithm:
    env = make_vec_env(env_id, n_envs=N_ENVS, seed=seed)
    params: dict[str, Any] = dict(n_steps=N_STEPS, seed=seed, device="cpu")
    if algo is not A2C:
        params.update(batch_size=32, n_epochs=2)
    if algo is PPODICE:
        params.update(n_disc_steps=1)
    params.update(kwargs)
    return algo("MlpPolicy", env, **params)


def _progress(path: Path) -> pd.DataFrame:
    return pd.read_csv(path / "progress.csv")


# ------------------------------------------------------------------------------------------------
# Construction
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "factory, name",
    [
        (lambda: PolicyDiagnosticsCallback(n_bins=1), "n_bins"),
        (lambda: PolicyDiagnosticsCallback(n_bins=2.5), "n_bins"),
        (lambda: PolicyDiagnosticsCallback(n_states=0), "n_states"),
        (lambda: PolicyDiagnosticsCallback(n_entropy_states=0), "n_entropy_states"),
        (lambda: PolicyDiagnosticsCallback(update_freq=0), "update_freq"),
        (lambda: PolicyDiagnosticsCallback(n_entropy_samples=0), "n_entropy_samples"),
        (lambda: EntropyCollapseCallback(fraction=0.0), "fraction"),
        (lambda: EntropyCollapseCallback(fraction=1.0), "fraction"),
        (lambda: EntropyCollapseCallback(fraction=-0.5), "fraction"),
        (lambda: EntropyCollapseCallback(fraction=float("nan")), "fraction"),
        (lambda: EntropyCollapseCallback(window=0), "window"),
        (lambda: StopTrainingOnRewardLowerBound(threshold=1.0, n_episodes=1), "n_episodes"),
        (lambda: StopTrainingOnRewardLowerBound(threshold=float("nan")), "threshold"),
    ],
)
def test_bad_parameters_raise_at_construction(factory: Any, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        factory()


def test_collapse_callback_needs_a_diagnostics_parent() -> None:
    with pytest.raises(ValueError, match="PolicyDiagnosticsCallback"):
        _make(PPO, "CartPole-v1").learn(ROLLOUT, callback=EntropyCollapseCallback())


# ------------------------------------------------------------------------------------------------
# Runs: keys in progress.csv, one row per update, timesteps
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
@pytest.mark.parametrize("algo", [PPO, PPODICE, A2C])
def test_runs_log_every_update(algo: type[BaseAlgorithm], env_id: str, tmp_path: Path) -> None:
    model = _make(algo, env_id)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    callback = PolicyDiagnosticsCallback(csv_path=tmp_path / "diagnostics.csv")
    model.learn(N_ITERATIONS * ROLLOUT, callback=callback, log_interval=1)

    progress = _progress(tmp_path)
    expected_keys = (
        KEYS + (["clip_fraction"] if algo is not A2C else []) + (["log_std_mean"] if env_id == "Pendulum-v1" else [])
    )
    for key in expected_keys:
        assert f"diagnostics/{key}" in progress.columns, key
    assert ("diagnostics/clip_fraction" in progress.columns) == (algo is not A2C)
    assert ("diagnostics/log_std_mean" in progress.columns) == (env_id == "Pendulum-v1")
    # No update is lost: each one's values reach progress.csv, the last one through the final dump
    rows = progress.dropna(subset=["diagnostics/iteration"])
    assert rows["diagnostics/iteration"].tolist() == [1, 2, 3]
    assert progress["time/total_timesteps"].notna().all()  # the final dump's row is labelled too
    assert rows["diagnostics/timesteps"].tolist() == [ROLLOUT, 2 * ROLLOUT, 3 * ROLLOUT]
    # SB3's train/* and our diagnostics/* of one row describe the same update
    np.testing.assert_array_equal(rows["train/n_updates"], rows["diagnostics/n_updates"])
    assert (rows["diagnostics/kl_mean"] >= 0).all() and (rows["diagnostics/kl_max"] >= rows["diagnostics/kl_mean"]).all()
    assert rows["diagnostics/discretized_entropy_normalized"].between(0, 1).all()

    own = pd.read_csv(tmp_path / "diagnostics.csv")
    assert own["iteration"].tolist() == [1, 2, 3]
    assert own["timesteps"].tolist() == [ROLLOUT, 2 * ROLLOUT, 3 * ROLLOUT]
    assert [h.iteration for h in callback.history] == [1, 2, 3]


def test_own_csv_keeps_updates_that_log_interval_skips(tmp_path: Path) -> None:
    model = _make(A2C, "CartPole-v1")
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(4 * ROLLOUT, callback=PolicyDiagnosticsCallback(csv_path=tmp_path / "d.csv"), log_interval=100)
    assert pd.read_csv(tmp_path / "d.csv")["iteration"].tolist() == [1, 2, 3, 4]
    # progress.csv only has the final dump, which carries the last update
    assert _progress(tmp_path)["diagnostics/iteration"].dropna().tolist() == [4]
    with pytest.raises(ValueError, match="columns"):
        StopTrainingOnRewardLowerBound(1.0, csv_path=tmp_path / "d.csv").init_callback(model)


class _TensorBoardLike(KVWriter):
    """Records what SB3's TensorBoard writer writes: at each dump, the step and the keys not excluded from it."""

    def __init__(self) -> None:
        self.dumps: list[tuple[int, dict[str, Any]]] = []

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        kept = {k: v for k, v in key_values.items() if not (key_excluded.get(k) and "tensorboard" in key_excluded[k])}
        self.dumps.append((step, kept))

    def close(self) -> None:
        pass


def test_tensorboard_gets_the_timesteps_to_realign_the_curves(tmp_path: Path) -> None:
    model = _make(PPO, "Pendulum-v1")
    board = _TensorBoardLike()
    model.set_logger(Logger(folder=str(tmp_path), output_formats=[board]))
    model.learn(N_ITERATIONS * ROLLOUT, callback=PolicyDiagnosticsCallback(), log_interval=1)
    dumps = [(step, values) for step, values in board.dumps if "diagnostics/kl_mean" in values]
    # Update k is written at the next dump, step T_{k+1}, with SB3's train/* of the same update; the last
    # one by the final dump at its own timestep: only diagnostics/timesteps gives the right x axis
    assert [(step, v["diagnostics/timesteps"], v["diagnostics/iteration"]) for step, v in dumps] == [
        (2 * ROLLOUT, ROLLOUT, 1),
        (3 * ROLLOUT, 2 * ROLLOUT, 2),
        (3 * ROLLOUT, 3 * ROLLOUT, 3),
    ]
    # SB3's train/* of the same update are in the same dumps (train/n_updates itself is kept out of TensorBoard)
    assert all("train/approx_kl" in v and "train/n_updates" not in v for _, v in dumps)
    assert [v["diagnostics/n_updates"] for _, v in dumps] == [2, 4, 6]  # PPO counts n_epochs (2) per train()


@pytest.mark.parametrize("algo", [PPO, PPODICE, A2C])
def test_callback_does_not_change_training(algo: type[BaseAlgorithm]) -> None:
    plain = _make(algo, "Pendulum-v1").learn(2 * ROLLOUT)
    watched = _make(algo, "Pendulum-v1").learn(
        2 * ROLLOUT, callback=PolicyDiagnosticsCallback(n_states=40, n_entropy_states=10)
    )
    for (name, a), (_, b) in zip(plain.policy.state_dict().items(), watched.policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name


# ------------------------------------------------------------------------------------------------
# Exact KL and clip fraction against independent recomputation
# ------------------------------------------------------------------------------------------------
class _KeepOldPolicy(BaseCallback):
    """Oracle helper: a deep copy of the policy and the rollout at the end of each rollout."""

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.rollout_buffer
        # (deepcopy of the policy itself fails under gSDE: its noise matrices are not graph leaves)
        policy = self.model.policy
        self.old_policy = type(policy)(**policy._get_constructor_parameters())
        self.old_policy.load_state_dict(copy.deepcopy(policy.state_dict()))
        self.obs = th.as_tensor(buf.observations.reshape(-1, *buf.observations.shape[2:]).copy())
        self.actions = th.as_tensor(buf.actions.reshape(-1, buf.actions.shape[-1]).copy())
        self.log_probs = th.as_tensor(buf.log_probs.reshape(-1).copy())


@pytest.mark.parametrize(
    "env_id, use_sde, policy",
    [
        ("Pendulum-v1", False, "MlpPolicy"),
        ("Pendulum-v1", True, "MlpPolicy"),
        ("Pendulum-v1", False, SquashedGaussianActorCriticPolicy),  # tanh without gSDE
        ("CartPole-v1", False, "MlpPolicy"),
    ],
    ids=["gaussian", "gsde", "squashed", "categorical"],
)
def test_exact_kl_and_clip_fraction_match_recomputation(env_id: str, use_sde: bool, policy: Any) -> None:
    env = make_vec_env(env_id, n_envs=N_ENVS, seed=0)
    model = PPO(
        policy, env, n_steps=N_STEPS, batch_size=32, n_epochs=4, learning_rate=3e-3, use_sde=use_sde, seed=0, device="cpu"
    )
    oracle, diagnostics = _KeepOldPolicy(), PolicyDiagnosticsCallback()
    model.learn(2 * ROLLOUT, callback=[oracle, diagnostics])
    last = diagnostics.history[-1]
    with th.no_grad():
        old, new = oracle.old_policy.get_distribution(oracle.obs), model.policy.get_distribution(oracle.obs)
        kl = th.distributions.kl_divergence(old.distribution, new.distribution)
        kl = kl.sum(-1) if kl.dim() == 2 else kl
        actions = oracle.actions.long().flatten() if env_id == "CartPole-v1" else oracle.actions
        ratio = th.exp(new.log_prob(actions) - oracle.log_probs)
    assert last.kl_mean == pytest.approx(float(kl.mean()), rel=1e-5)
    assert last.kl_max == pytest.approx(float(kl.max()), rel=1e-5)
    assert last.kl_mean > 0
    assert last.clip_fraction == pytest.approx(float((th.abs(ratio - 1) > 0.2).float().mean()), abs=1e-9)


def _oracle_discretized_entropy(
    mean: np.ndarray, std: np.ndarray, low: np.ndarray, high: np.ndarray, squashed: bool, n_bins: int = 1000
) -> float:
    """scipy: 1000 equal bins on the env's bounds, CDF differences, the tails in the end bins; mean over dims and states."""
    edges = np.linspace(low, high, n_bins + 1, axis=1)[:, 1:-1]  # (d, n_bins - 1) interior edges, env units
    if squashed:  # action = low + (tanh(u) + 1) / 2 * (high - low): the edges in the Gaussian variable u
        edges = np.arctanh(2.0 * (edges - low[:, None]) / (high - low)[:, None] - 1.0)
    cdf = stats.norm.cdf(edges[None], loc=mean[..., None], scale=std[..., None])
    probs = np.diff(cdf, prepend=0.0, append=1.0, axis=-1)
    return float(stats.entropy(probs, axis=-1).mean())


@pytest.mark.parametrize("policy", ["MlpPolicy", SquashedGaussianActorCriticPolicy], ids=["clipped", "squashed"])
def test_discretized_entropy_matches_scipy_oracle(policy: Any) -> None:
    env = make_vec_env("Pendulum-v1", n_envs=N_ENVS, seed=0)
    model = PPO(policy, env, n_steps=N_STEPS, batch_size=32, n_epochs=4, learning_rate=3e-3, seed=0, device="cpu")
    oracle, diagnostics = _KeepOldPolicy(), PolicyDiagnosticsCallback()
    model.learn(2 * ROLLOUT, callback=[oracle, diagnostics])
    last = diagnostics.history[-1]  # computed at the end of training, on the last rollout's states
    with th.no_grad():
        normal = model.policy.get_distribution(oracle.obs).distribution  # the new policy (pre-tanh if squashed)
    space = model.action_space
    expected = _oracle_discretized_entropy(
        normal.mean.double().numpy(),
        normal.stddev.double().numpy(),
        space.low.astype(np.float64),
        space.high.astype(np.float64),
        squashed=policy is SquashedGaussianActorCriticPolicy,
    )
    assert last.discretized_entropy == pytest.approx(expected, abs=1e-9)
    assert last.discretized_entropy_normalized == pytest.approx(expected / math.log(1000), abs=1e-12)
    assert 0 < expected < math.log(1000)
    if policy is SquashedGaussianActorCriticPolicy:
        # log(1 - tanh^2) <= 0: the squashed entropy is below the Gaussian's, both in env units (log 2 per dim)
        gaussian = float(normal.entropy().sum(-1).mean()) + math.log(2.0)
        assert last.entropy is not None and last.entropy < gaussian
        assert last.log_std_mean == pytest.approx(float(normal.stddev.log().mean()), abs=1e-6)


def test_exact_kl_is_of_the_order_of_sb3_k3_estimate(tmp_path: Path) -> None:
    model = _make(PPO, "Pendulum-v1", learning_rate=1e-3, n_epochs=5)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(3 * ROLLOUT, callback=PolicyDiagnosticsCallback(), log_interval=1)
    rows = _progress(tmp_path).dropna(subset=["diagnostics/kl_mean", "train/approx_kl"])
    assert len(rows) >= 2
    # SB3's approx_kl: the k3 estimate averaged over the last epoch's minibatches, while the policy still
    # moves; the exact KL of the whole update is at least of its order of magnitude
    assert (rows["train/approx_kl"] > 0).all()
    assert (rows["diagnostics/kl_mean"] >= 0.1 * rows["train/approx_kl"]).all()


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_kl_is_zero_when_the_update_changes_nothing(env_id: str) -> None:
    diagnostics = PolicyDiagnosticsCallback()
    _make(PPO, env_id, learning_rate=0.0).learn(2 * ROLLOUT, callback=diagnostics)
    for update in diagnostics.history:
        assert update.kl_mean == 0.0 and update.kl_max == 0.0 and update.clip_fraction == 0.0
    # The initial policy's discretised entropy (the collapse reference) is update 1's, on the same states
    assert diagnostics.initial_discretized_entropy is not None
    assert diagnostics.history[0].discretized_entropy == diagnostics.initial_discretized_entropy


@pytest.mark.parametrize(
    "env, kwargs",
    [
        (lambda: "Pendulum-v1", dict(use_sde=True, policy_kwargs=dict(squash_output=True))),
        (lambda: IdentityEnvMultiDiscrete(dim=3), {}),
        (lambda: IdentityEnvMultiBinary(dim=3), {}),
        (lambda: SimpleMultiObsEnv(random_start=False), dict(policy="MultiInputPolicy")),
    ],
    ids=["squashed-gsde", "multi-discrete", "multi-binary", "dict-obs"],
)
def test_other_distributions_and_observations(env: Any, kwargs: dict[str, Any]) -> None:
    policy = kwargs.pop("policy", "MlpPolicy")
    model = PPO(policy, env(), n_steps=N_STEPS, batch_size=32, n_epochs=2, seed=0, device="cpu", **kwargs)
    diagnostics = PolicyDiagnosticsCallback()
    model.learn(2 * N_STEPS, callback=diagnostics)
    assert len(diagnostics.history) == 2
    for update in diagnostics.history:
        for key in ("kl_mean", "kl_max", "clip_fraction", "entropy", "discretized_entropy"):
            value = getattr(update, key)
            assert value is not None and math.isfinite(value), key
        assert update.kl_mean >= 0  # type: ignore[operator]
        assert 0 < update.discretized_entropy_normalized <= 1 + 1e-12  # type: ignore[operator]


# ------------------------------------------------------------------------------------------------
# Off-policy
# ------------------------------------------------------------------------------------------------
def _off_policy(algo: type[BaseAlgorithm], **kwargs: Any) -> BaseAlgorithm:
    params: dict[str, Any] = dict(learning_starts=50, train_freq=10, gradient_steps=1, batch_size=32, seed=0, device="cpu")
    params.update(kwargs)
    return algo("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[16]), **params)


@pytest.mark.parametrize("sigma, expected", [(0.1, None), (0.0, 0.0)])
def test_td3_logs_discretized_entropy_of_action_plus_noise(sigma: float, expected: float | None, tmp_path: Path) -> None:
    noise = NormalActionNoise(np.zeros(1), np.full(1, sigma)) if sigma > 0 else None
    model = _off_policy(TD3, action_noise=noise)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    diagnostics = PolicyDiagnosticsCallback(update_freq=3, n_states=64)
    model.learn(200, callback=diagnostics)
    progress = _progress(tmp_path)
    assert "diagnostics/discretized_entropy" in progress.columns
    assert "diagnostics/kl_mean" not in progress.columns  # deterministic actor: no distribution to compare
    # Updates only after learning_starts, every 3rd from the first: 15 train() calls -> 5 diagnosed
    assert [h.timesteps for h in diagnostics.history] == [60, 90, 120, 150, 180]
    for update in diagnostics.history:
        if expected is not None:
            assert update.discretized_entropy == pytest.approx(expected, abs=1e-9)
        else:
            # Bins of width 0.002 on [-1, 1], noise std 0.1: about H(N(0, 0.1^2)) + log(1 / 0.002), less
            # where clipping piles mass on an end bin
            unclipped = 0.5 * math.log(2 * math.pi * math.e * sigma**2) + math.log(500)
            assert 0.5 < update.discretized_entropy <= unclipped + 1e-3


def test_sac_logs_kl_and_entropy() -> None:
    diagnostics = PolicyDiagnosticsCallback(update_freq=5, n_states=64)
    _off_policy(SAC).learn(150, callback=diagnostics)
    assert len(diagnostics.history) == 2
    for update in diagnostics.history:
        assert update.kl_mean is not None and update.kl_mean > 0
        assert update.entropy is not None and update.log_std_mean is not None
        assert update.clip_fraction is None
        assert 0 < update.discretized_entropy_normalized <= 1  # type: ignore[operator]


# ------------------------------------------------------------------------------------------------
# Entropy collapse
# ------------------------------------------------------------------------------------------------
def test_detector_fires_on_a_collapsing_trace_only() -> None:
    collapsing = [1.0, 0.9, 0.45, 0.4, 0.3, 0.2, 0.1]
    detector = EntropyCollapseDetector(fraction=0.5, window=3)
    fired = [detector.update(h) for h in collapsing]
    assert fired == [False, False, False, False, True, False, False]  # 3rd consecutive value below 0.5
    assert detector.detected_at == 4 and detector.collapsed

    stable = EntropyCollapseDetector(fraction=0.5, window=3)
    assert not any(stable.update(h) for h in [1.0, 0.95, 0.9, 0.92, 0.88, 0.91, 0.9, 0.89])
    dips = EntropyCollapseDetector(fraction=0.5, window=3)  # below twice, back up, below twice: never 3 in a row
    assert not any(dips.update(h) for h in [1.0, 0.4, 0.4, 0.6, 0.4, 0.4, 0.6])
    # A good mean return means the low entropy is success, not collapse
    succeeding = EntropyCollapseDetector(fraction=0.5, window=2, return_threshold=100.0)
    assert not any(succeeding.update(h, mean_return=150.0) for h in [1.0, 0.3, 0.2, 0.1])
    assert succeeding.update(0.1, mean_return=None) is False and succeeding.update(0.1, mean_return=50.0) is True


class _ScriptedDiagnostics(PolicyDiagnosticsCallback):
    """Real callback plumbing, scripted discretised entropy: update k reports ``trace[k - 1]``."""

    def __init__(self, trace: list[float], **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.trace = trace

    def _on_training_start(self) -> None:
        super()._on_training_start()  # a fresh run resets the reference: script it again
        if self.initial_discretized_entropy is None:
            self.initial_discretized_entropy = 1.0

    def compute_diagnostics(self, snapshot: Any) -> UpdateDiagnostics:
        real = super().compute_diagnostics(snapshot)
        return UpdateDiagnostics(
            real.timesteps, real.iteration, real.n_updates, discretized_entropy=self.trace[real.iteration - 1]
        )


def test_collapse_callback_warns_records_and_stops_at_next_step(tmp_path: Path) -> None:
    collapse = EntropyCollapseCallback(fraction=0.5, window=3, stop_training=True, csv_path=tmp_path / "collapse.csv")
    model = _make(PPO, "CartPole-v1")
    with pytest.warns(EntropyCollapseWarning, match="timestep 320"):
        model.learn(
            10 * ROLLOUT, callback=_ScriptedDiagnostics([1.0, 0.9, 0.4, 0.3, 0.2] + [0.1] * 5, callback_after_update=collapse)
        )
    # Fires on update 5 (3rd consecutive below 0.5), computed at the start of rollout 6; stops at its first step
    assert collapse.collapsed and collapse.collapse_timestep == 5 * ROLLOUT and collapse.collapse_iteration == 5
    assert model.num_timesteps == 5 * ROLLOUT + N_ENVS
    rows = pd.read_csv(tmp_path / "collapse.csv")
    assert rows["collapsed"].tolist() == [0, 0, 0, 0, 1]
    assert rows["n_below"].tolist() == [0, 0, 1, 2, 3]


@pytest.mark.parametrize(
    "trace, return_threshold", [([1.0, 0.9, 0.95, 0.85, 0.9, 0.92], math.inf), ([1.0, 0.3, 0.2, 0.1, 0.1, 0.1], 5.0)]
)
def test_collapse_callback_stays_quiet(trace: list[float], return_threshold: float) -> None:
    # A stable trace; or a low entropy while the mean return (CartPole, about 20) exceeds the threshold
    collapse = EntropyCollapseCallback(fraction=0.5, window=2, return_threshold=return_threshold, stop_training=True)
    model = _make(PPO, "CartPole-v1")
    with warnings.catch_warnings():
        warnings.simplefilter("error", EntropyCollapseWarning)
        model.learn(6 * ROLLOUT, callback=_ScriptedDiagnostics(trace, callback_after_update=collapse))
    assert not collapse.collapsed and collapse.collapse_timestep is None
    assert model.num_timesteps == 6 * ROLLOUT


def test_collapse_detection_starts_over_in_a_fresh_run() -> None:
    collapse = EntropyCollapseCallback(fraction=0.5, window=3, stop_training=True)
    diagnostics = _ScriptedDiagnostics([1.0, 0.9, 0.4, 0.3, 0.2] + [0.1] * 5, callback_after_update=collapse)
    for _ in range(2):  # the same callbacks, two fresh runs: the second detects (and stops) exactly like the first
        model = _make(PPO, "CartPole-v1")
        with pytest.warns(EntropyCollapseWarning, match="timestep 320"):
            model.learn(10 * ROLLOUT, callback=diagnostics)
        assert collapse.collapse_timestep == 5 * ROLLOUT and collapse.detector.detected_at == 4
        assert model.num_timesteps == 5 * ROLLOUT + N_ENVS
        assert [h.iteration for h in diagnostics.history] == [1, 2, 3, 4, 5]
    # A continued run keeps the collapse and, with stop_training, stops at its first step
    model.learn(ROLLOUT, callback=diagnostics, reset_num_timesteps=False)
    assert collapse.collapsed and model.num_timesteps == 5 * ROLLOUT + 2 * N_ENVS


def test_fresh_run_resets_a_reused_diagnostics_callback() -> None:
    reused = PolicyDiagnosticsCallback(n_states=40, n_entropy_states=10)
    _make(PPO, "Pendulum-v1", seed=1).learn(3 * ROLLOUT, callback=reused)
    assert len(reused.history) == 3
    model = _make(PPO, "Pendulum-v1", seed=2)
    model.learn(2 * ROLLOUT, callback=reused)
    fresh = PolicyDiagnosticsCallback(n_states=40, n_entropy_states=10)
    _make(PPO, "Pendulum-v1", seed=2).learn(2 * ROLLOUT, callback=fresh)
    # As if new: history, counters, collapse reference and the private generators (same state subsets)
    assert reused.history == fresh.history and len(fresh.history) == 2
    assert reused.initial_discretized_entropy == fresh.initial_discretized_entropy is not None
    # A continued run keeps everything: the history grows, the iteration keeps counting
    model.learn(ROLLOUT, callback=reused, reset_num_timesteps=False)
    assert [(h.iteration, h.timesteps) for h in reused.history] == [(1, ROLLOUT), (2, 2 * ROLLOUT), (3, 3 * ROLLOUT)]
    assert reused.initial_discretized_entropy == fresh.initial_discretized_entropy


def test_csv_auto_writes_to_the_logger_folder(tmp_path: Path) -> None:
    model = _make(A2C, "CartPole-v1")
    model.set_logger(configure(str(tmp_path / "run"), ["csv"]))
    diagnostics = PolicyDiagnosticsCallback(csv_path="auto", callback_after_update=EntropyCollapseCallback(csv_path="auto"))
    stop = StopTrainingOnRewardLowerBound(1e9, n_episodes=2, csv_path="auto")
    model.learn(2 * ROLLOUT, callback=[diagnostics, stop])
    assert diagnostics.csv_path == str(tmp_path / "run" / "diagnostics.csv")
    files = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert files == ["diagnostics.csv", "entropy_collapse.csv", "progress.csv", "reward_lower_bound.csv"]
    assert pd.read_csv(tmp_path / "run" / "diagnostics.csv")["iteration"].tolist() == [1, 2]
    assert pd.read_csv(tmp_path / "run" / "entropy_collapse.csv")["iteration"].tolist() == [1, 2]
    assert len(pd.read_csv(tmp_path / "run" / "reward_lower_bound.csv")) == len(model.ep_info_buffer) > 0
    # None (the default): no CSV
    assert PolicyDiagnosticsCallback().csv_path is None
    model.set_logger(configure(str(tmp_path / "quiet"), ["csv"]))
    model.learn(ROLLOUT, callback=[PolicyDiagnosticsCallback(), StopTrainingOnRewardLowerBound(1e9, n_episodes=2)])
    assert sorted(p.name for p in (tmp_path / "quiet").iterdir()) == ["progress.csv"]
    # "auto" with a logger that has no folder: an error, not a file somewhere unexpected
    model.set_logger(Logger(folder=None, output_formats=[]))
    with pytest.raises(ValueError, match="auto"):
        model.learn(ROLLOUT, callback=PolicyDiagnosticsCallback(csv_path="auto"))


# ------------------------------------------------------------------------------------------------
# Reward lower bound
# ------------------------------------------------------------------------------------------------
def test_reward_lower_bound_by_hand() -> None:
    # mean 2.5, std (ddof=1) sqrt(5/3), n = 4: 2.5 - 3 * 1.29099 / 2
    assert reward_lower_bound([1.0, 2.0, 3.0, 4.0]) == pytest.approx(2.5 - 3 * math.sqrt(5 / 3) / 2, abs=1e-12)
    assert reward_lower_bound([7.0, 7.0]) == 7.0
    with pytest.raises(ValueError):
        reward_lower_bound([1.0])


class _ScriptedReturnEnv(gym.Env):
    """Episodes of ``length`` steps; episode k pays ``returns[k]`` (the last one repeats) on its last step."""

    observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, returns: list[float], length: int) -> None:
        self.returns, self.length, self.episode, self.t = returns, length, 0, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        done = self.t == self.length
        reward = self.returns[min(self.episode, len(self.returns) - 1)] if done else 0.0
        self.episode += done
        return np.zeros(1, np.float32), reward, done, False, {}


LENGTHS = (3, 5)
RETURNS = ([1.0, 2.0, 4.0, 8.0, 9.0] + [10.0] * 20, [2.0, 4.0, 0.0] + [10.0] * 20)


def _expected_stop(threshold: float, n: int, horizon: int = 200) -> tuple[int, list[float]] | None:
    """The rule by hand: episodes in end order, ties by env index; first step where the bound holds."""
    window: deque[float] = deque(maxlen=n)
    order = []
    for t in range(1, horizon):
        for length, returns in zip(LENGTHS, RETURNS, strict=True):
            if t % length == 0:
                g = returns[min(t // length - 1, len(returns) - 1)]
                window.append(g)
                order.append(g)
                if len(window) == n and np.mean(window) - 3 * np.std(window, ddof=1) / math.sqrt(n) >= threshold:
                    return t, order
    return None


def _scripted_venv() -> DummyVecEnv:
    return DummyVecEnv(
        [lambda length=length, r=r: Monitor(_ScriptedReturnEnv(r, length)) for length, r in zip(LENGTHS, RETURNS, strict=True)]
    )


@pytest.mark.parametrize("n_steps", [5, 4])  # step 24 mid-rollout / the last step of rollout 6
def test_lower_bound_stops_exactly_where_the_formula_says(n_steps: int, tmp_path: Path) -> None:
    threshold, n = 7.0, 4
    expected = _expected_stop(threshold, n)
    assert expected is not None
    step, order = expected
    assert step == 24  # with env 1 before env 0 in the tie at step 15 the rule would fire at step 21
    model = A2C("MlpPolicy", _scripted_venv(), n_steps=n_steps, seed=0, device="cpu")
    stop = StopTrainingOnRewardLowerBound(threshold, n_episodes=n, csv_path=tmp_path / "lb.csv")
    model.learn(1000, callback=stop)

    assert stop.reached and stop.threshold_timestep == step * N_ENVS
    assert stop.threshold_iteration == math.ceil(step / n_steps)
    assert stop.lower_bound >= threshold
    assert model.num_timesteps == step * N_ENVS  # stopped at that very env step
    # No train() after the rollout during which the threshold was reached (A2C: one update per train())
    assert model._n_updates == stop.threshold_iteration - 1
    rows = pd.read_csv(tmp_path / "lb.csv")
    assert rows["episode_return"].tolist() == order  # end order, ties by env index
    assert rows["reached"].tolist() == [0] * (len(order) - 1) + [1]
    assert rows["timesteps"].iloc[-1] == step * N_ENVS


def test_lower_bound_starts_over_in_a_fresh_run() -> None:
    stop = StopTrainingOnRewardLowerBound(7.0, n_episodes=4)
    for _ in range(2):  # the same callback, two fresh runs: both stop at step 24
        model = A2C("MlpPolicy", _scripted_venv(), n_steps=5, seed=0, device="cpu")
        model.learn(1000, callback=stop)
        assert stop.reached and stop.threshold_timestep == model.num_timesteps == 24 * N_ENVS
        assert stop.threshold_iteration == 5
    # A continued run of a run that reached the threshold stops at its first step
    model.learn(100, callback=stop, reset_num_timesteps=False)
    assert model.num_timesteps == 25 * N_ENVS and stop.threshold_timestep == 24 * N_ENVS


def test_lower_bound_does_not_stop_below_threshold() -> None:
    assert _expected_stop(10.5, 4) is None
    model = A2C("MlpPolicy", _scripted_venv(), n_steps=5, seed=0, device="cpu")
    stop = StopTrainingOnRewardLowerBound(10.5, n_episodes=4)
    model.learn(100, callback=stop)
    assert not stop.reached and stop.threshold_timestep is None and model.num_timesteps == 100
    assert stop.lower_bound == pytest.approx(10.0)


@pytest.mark.parametrize("cap", [1, 3])
def test_stop_training_on_max_iterations_runs_exactly_cap_updates(cap):
    from sb3_ppodice.common.callbacks import StopTrainingOnMaxIterations

    model = PPO("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, n_epochs=2, seed=0, device="cpu")
    callback = StopTrainingOnMaxIterations(cap)
    model.learn(10_000, callback=callback)
    assert callback.completed == cap and model._n_updates == 2 * cap  # n_epochs updates per iteration
    assert model.num_timesteps == 32 * cap + 1  # stopped at the first step of the next rollout
    with pytest.raises(ValueError, match="max_iterations"):
        StopTrainingOnMaxIterations(0)
