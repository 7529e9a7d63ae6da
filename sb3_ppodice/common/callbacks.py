"""
Diagnostics callbacks: what a policy update did to the action distribution, entropy-collapse
detection, and the reward lower-bound stopping rule of the step-size study.

- :class:`PolicyDiagnosticsCallback`: exact KL(old || new) over the rollout, clip fraction after the
  whole update, entropy, discretised action entropy and mean log std, for every (or every
  ``update_freq``-th) policy update; PPO, PPODICE, A2C, and SAC / TD3 where each quantity applies.
- :class:`EntropyCollapseCallback`: child of :class:`PolicyDiagnosticsCallback`; warns (and can stop
  training) when the discretised entropy stays below a fraction of its initial value.
- :class:`StopTrainingOnRewardLowerBound`: stops when ``mean(G) - 3 std(G) / sqrt(n) >= threshold`` over
  the last ``n`` episode returns.

Each can also append its rows to a CSV file (``csv_path``; ``"auto"``: a file in the logger's folder),
so that a harness can read them without TensorBoard. The maths lives in :mod:`sb3_ppodice.common.distributions`.
"""

import csv
import math
import os
import warnings
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, EventCallback
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, VectorizedActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.utils import obs_as_tensor

from sb3_ppodice.common.distributions import (
    BernoulliParams,
    CategoricalParams,
    DistributionParams,
    GaussianParams,
    MultiCategoricalParams,
    bernoulli_entropy,
    categorical_entropy,
    discretized_gaussian_entropy,
    entropy,
    kl_divergence,
    params_from_sb3_distribution,
)

__all__ = [
    "EntropyCollapseCallback",
    "EntropyCollapseDetector",
    "EntropyCollapseWarning",
    "PolicyDiagnosticsCallback",
    "StopTrainingOnRewardLowerBound",
    "UpdateDiagnostics",
    "reward_lower_bound",
]

CsvPath = str | os.PathLike[str] | None
# csv_path value meaning "a file in the logger's folder"
_AUTO = "auto"

# Replay-buffer states used off-policy when ``n_states`` is None, and the default ``update_freq`` there
# (an off-policy "update" is one train() call, i.e. every ``train_freq`` steps).
_DEFAULT_REPLAY_STATES = 1024
_DEFAULT_OFF_POLICY_FREQ = 1000


# ------------------------------------------------------------------------------------------------
# Parameter checks: ValueError at construction, naming the parameter and the allowed values
# ------------------------------------------------------------------------------------------------
def _check_int(name: str, value: Any, minimum: int, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        allowed = f"an integer >= {minimum}" + (" or None" if allow_none else "")
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


def _check_real(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or math.isnan(value):
        raise ValueError(f"{name} must be a real number (not NaN), got {value!r}")


class _CsvRows:
    """
    Appends rows to a CSV file, writing the header when the file is new or empty.

    :param path: The file; ``"auto"``: ``default_name`` in the logger's folder, resolved by :meth:`open`;
        None: no file
    :param fieldnames: The columns
    :param default_name: File name used with ``path="auto"``
    """

    def __init__(self, path: CsvPath, fieldnames: Sequence[str], default_name: str) -> None:
        self.requested = None if path is None else os.fspath(path)
        self.auto = self.requested == _AUTO
        self.path = None if self.auto else self.requested
        self.default_name = default_name
        self.fieldnames = list(fieldnames)
        self._pending: list[dict[str, Any]] = []

    def open(self, log_dir: str | None) -> None:
        """
        Resolve ``"auto"`` to ``log_dir`` (each ``learn()`` call: a fresh run may log to a new folder),
        create the folder and check that an existing file has the same columns.

        :param log_dir: The logger's folder (``logger.get_dir()``)
        """
        if self.auto:
            if log_dir is None:
                raise ValueError('csv_path="auto" writes to the logger\'s folder, but the logger has none: pass a path')
            self.flush()  # rows queued for a previous folder stay there
            self.path = os.path.join(log_dir, self.default_name)
        if self.path is None:
            return
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        if os.path.exists(self.path) and os.path.getsize(self.path) > 0:
            with open(self.path, newline="") as file:
                header = next(csv.reader(file), [])
            if header != self.fieldnames:
                raise ValueError(f"{self.path} exists with columns {header}, expected {self.fieldnames}: use another csv_path")

    def add(self, row: Mapping[str, Any]) -> None:
        """Queue a row (``None`` values become empty cells); :meth:`flush` writes it."""
        if self.path is not None:
            self._pending.append({key: ("" if value is None else value) for key, value in row.items()})

    def flush(self) -> None:
        """Write the queued rows."""
        if self.path is None or not self._pending:
            return
        new_file = not os.path.exists(self.path) or os.path.getsize(self.path) == 0
        with open(self.path, "a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=self.fieldnames)
            if new_file:
                writer.writeheader()
            writer.writerows(self._pending)
        self._pending = []


# ------------------------------------------------------------------------------------------------
# Reading an SB3 model's action distribution
# ------------------------------------------------------------------------------------------------
@dataclass
class _PolicyOutput:
    """The action distribution of a model on a batch of states."""

    params: DistributionParams
    # Bounds for the discretised entropy (Box), in the space where ``params`` lives; None: not bounded.
    low: np.ndarray | None
    high: np.ndarray | None
    # False for a deterministic actor plus exploration noise (TD3): no KL, entropy or log std then.
    stochastic: bool
    # Half-widths of the env's Box when the action is squashed to [-1, 1] (entropy in env units)
    squash_half_range: np.ndarray | None = None
    sb3_distribution: Distribution | None = None


def _normal_noise(action_noise: ActionNoise | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(mean, std) of a Gaussian exploration noise, or None when there is none or it is not Gaussian."""
    noise = action_noise.base_noise if isinstance(action_noise, VectorizedActionNoise) else action_noise
    if isinstance(noise, NormalActionNoise):
        return np.asarray(noise._mu, dtype=np.float64), np.asarray(noise._sigma, dtype=np.float64)
    return None


def _box_bounds(space: spaces.Space) -> tuple[np.ndarray | None, np.ndarray | None]:
    if isinstance(space, spaces.Box):
        low, high = space.low.astype(np.float64).reshape(-1), space.high.astype(np.float64).reshape(-1)
        if np.isfinite(low).all() and np.isfinite(high).all():
            return low, high
    return None, None


def _policy_output(model: Any, obs: PyTorchObs) -> _PolicyOutput | None:
    """
    The model's action distribution on ``obs`` (call under ``th.no_grad()``), or None when there is
    none this module understands (e.g. DQN, or TD3 with a non-Gaussian noise).
    """
    policy = model.policy
    space = model.action_space
    low, high = _box_bounds(space)
    if isinstance(policy, ActorCriticPolicy):  # PPO, PPODICE, A2C
        dist = policy.get_distribution(obs)
        params = params_from_sb3_distribution(dist)
        output = _PolicyOutput(params, low, high, stochastic=True, sb3_distribution=dist)
    else:
        actor = getattr(policy, "actor", None)
        if actor is None or not isinstance(space, spaces.Box):
            return None
        if hasattr(actor, "get_action_dist_params"):  # SAC: tanh-squashed Gaussian
            mean, log_std, kwargs = actor.get_action_dist_params(obs)
            dist = actor.action_dist.proba_distribution(mean, log_std, **kwargs)
            output = _PolicyOutput(params_from_sb3_distribution(dist), low, high, stochastic=True, sb3_distribution=dist)
        else:
            # TD3 / DDPG: the action is clip(actor(s) + noise, -1, 1) in the scaled space (see
            # OffPolicyAlgorithm._sample_action): a clipped Gaussian there, a point mass without noise.
            noise = _normal_noise(model.action_noise)
            if noise is None and model.action_noise is not None:
                return None
            mean = actor(obs).to(th.float64)
            noise_mean, noise_std = noise if noise is not None else (np.zeros(1), np.zeros(1))
            params = GaussianParams(
                mean=mean + th.as_tensor(noise_mean, dtype=th.float64, device=mean.device),
                std=th.as_tensor(noise_std, dtype=th.float64, device=mean.device).expand_as(mean),
            )
            ones = np.ones(mean.shape[1])
            return _PolicyOutput(params, -ones, ones, stochastic=False)
    if isinstance(output.params, GaussianParams) and output.params.squashed and low is not None and high is not None:
        # SB3 squashes to [-1, 1] and maps linearly to [low, high]: equal bins in one are equal in the other.
        output.squash_half_range = (high - low) / 2.0
        output.low, output.high = -np.ones_like(low), np.ones_like(high)
    return output


def _select(params: DistributionParams, index: th.Tensor | None) -> DistributionParams:
    """Rows ``index`` of a distribution (all rows when None)."""
    if index is None:
        return params
    if isinstance(params, GaussianParams):
        return GaussianParams(params.mean[index], params.std[index], params.squashed)
    if isinstance(params, CategoricalParams):
        return CategoricalParams(params.logits[index])
    if isinstance(params, MultiCategoricalParams):
        return MultiCategoricalParams(tuple(lg[index] for lg in params.logits))
    return BernoulliParams(params.logits[index])


def _discretized_entropy(output: _PolicyOutput, n_bins: int) -> tuple[float, float] | None:
    """(entropy in nats, normalised to [0, 1]), averaged over dimensions and states; None if undefined."""
    params = output.params
    if isinstance(params, GaussianParams):
        if output.low is None or output.high is None:
            return None
        per_state_dim = discretized_gaussian_entropy(params.mean, params.std, output.low, output.high, n_bins, params.squashed)
        value = per_state_dim.mean().item()
        return value, value / math.log(n_bins)
    if isinstance(params, CategoricalParams):
        n_actions = params.logits.shape[-1]
        value = categorical_entropy(params.logits.double()).mean().item()
        return value, (value / math.log(n_actions) if n_actions > 1 else float("nan"))
    if isinstance(params, MultiCategoricalParams):
        per_dim = [categorical_entropy(lg.double()).mean().item() for lg in params.logits]
        sizes = [lg.shape[-1] for lg in params.logits]
        normalized = [h / math.log(k) for h, k in zip(per_dim, sizes, strict=True) if k > 1]
        return float(np.mean(per_dim)), (float(np.mean(normalized)) if normalized else float("nan"))
    value = bernoulli_entropy(params.logits.double()).mean().item()
    return value, value / math.log(2.0)


def _to_float64(params: DistributionParams) -> DistributionParams:
    if isinstance(params, GaussianParams):
        return GaussianParams(params.mean.double(), params.std.double(), params.squashed)
    if isinstance(params, CategoricalParams):
        return CategoricalParams(params.logits.double())
    if isinstance(params, MultiCategoricalParams):
        return MultiCategoricalParams(tuple(lg.double() for lg in params.logits))
    return BernoulliParams(params.logits.double())


# ------------------------------------------------------------------------------------------------
# PolicyDiagnosticsCallback
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class UpdateDiagnostics:
    """
    Diagnostics of one policy update (None where a quantity does not apply).

    :param timesteps: ``model.num_timesteps`` when the update ran (end of the rollout it trained on)
    :param iteration: Number of rollouts collected when the update ran (SB3's ``time/iterations`` on-policy)
    :param n_updates: ``model._n_updates`` after the update (SB3's ``train/n_updates``)
    :param kl_mean: Mean over the states of the exact KL(old || new)
    :param kl_max: Max over the states of the exact KL(old || new)
    :param clip_fraction: Fraction of the rollout samples with ``|ratio - 1| > clip_range`` after the update
    :param entropy: Mean entropy (differential for Gaussians) of the updated policy, summed over dimensions
    :param discretized_entropy: Discretised entropy in nats, averaged over dimensions and states
    :param discretized_entropy_normalized: The same divided by ``log(n_bins)`` (``log(n)`` for Discrete)
    :param log_std_mean: Mean log standard deviation of the (pre-squash) Gaussian, over states and dimensions
    """

    timesteps: int
    iteration: int
    n_updates: int
    kl_mean: float | None = None
    kl_max: float | None = None
    clip_fraction: float | None = None
    entropy: float | None = None
    discretized_entropy: float | None = None
    discretized_entropy_normalized: float | None = None
    log_std_mean: float | None = None


_DIAGNOSTIC_FIELDS = [f.name for f in fields(UpdateDiagnostics)]


@dataclass
class _Snapshot:
    """What is kept at ``_on_rollout_end`` to describe the update that follows."""

    obs: PyTorchObs
    entropy_index: th.Tensor | None
    old: _PolicyOutput | None
    actions: th.Tensor | None
    old_log_prob: th.Tensor | None
    n_updates: int
    timesteps: int
    iteration: int


class PolicyDiagnosticsCallback(EventCallback):
    """
    After each policy update, log what it did to the action distribution, on the states of the rollout
    it trained on (on-policy) or on a replay-buffer sample (off-policy):

    - ``diagnostics/kl_mean``, ``diagnostics/kl_max``: exact KL(old || new) (closed form for diagonal
      Gaussians, squashed or not, categoricals, multi-categoricals and Bernoullis) over the states,
      between the policy that collected the rollout and the updated one; not SB3's last-epoch estimate;
    - ``diagnostics/clip_fraction`` (PPO family): fraction of the rollout samples whose ratio
      ``pi_new(a|s) / pi_old(a|s)`` is off by more than the clip range after the whole update;
    - ``diagnostics/entropy``: mean entropy of the updated policy, summed over action dimensions (SB3's
      convention); differential for Gaussians, in the env's action units (Monte Carlo for squashed ones);
    - ``diagnostics/discretized_entropy`` and ``diagnostics/discretized_entropy_normalized`` (divided by
      ``log(n_bins)``): each Box dimension's ``[low, high]`` split into ``n_bins`` equal bins, bin masses
      from the CDF with the mass outside the bounds in the end bins (what clipping does); Gaussian,
      tanh-squashed Gaussian, and for TD3 the deterministic action plus its Gaussian exploration noise
      (clipped to the bounds). Discrete: the categorical entropy, normalised by ``log(n)``;
    - ``diagnostics/log_std_mean``: mean log std of the (pre-squash) Gaussian, per state (under gSDE the
      std of the action, not of the noise matrix);
    - ``diagnostics/timesteps``, ``diagnostics/iteration``, ``diagnostics/n_updates``: the update these
      values describe (written to every output format, TensorBoard included, so that curves can be
      realigned; see below).

    Timing. SB3 has no hook after ``train()``. At ``_on_rollout_end`` this callback keeps the rollout's
    states, actions and log-probabilities and the old distribution's parameters (the buffer's arrays are
    rebound by ``reset()`` before the next ``_on_rollout_start``), and computes after the update at the
    next ``_on_rollout_start``, or at ``_on_training_end`` for the last update. Update ``k`` (the
    ``train()`` after rollout ``k``, which ended at ``T_k`` timesteps) is recorded with
    ``diagnostics/timesteps = T_k``, ``diagnostics/iteration = k`` and ``diagnostics/n_updates`` (SB3's
    ``train/n_updates`` after it).

    Where the values land. On-policy, SB3 dumps the logger after collecting a rollout and *before*
    ``train()``, with ``step = num_timesteps``. Its ``train/*`` values of update ``k`` and these
    ``diagnostics/*`` values are both recorded between the dump after rollout ``k`` and the one after
    rollout ``k + 1``, so both land one rollout late, in the dump at ``T_{k+1}``: the ``progress.csv``
    row with ``time/total_timesteps = T_{k+1}`` (and ``time/iterations = k + 1``), and the TensorBoard
    event at step ``T_{k+1}``. In one row (or at one TensorBoard step) the ``train/*`` and
    ``diagnostics/*`` values describe the same update, ``k``. The last update, which SB3 never writes,
    is written by this callback: at ``_on_training_end`` it dumps the logger with ``step = T_K``, the
    timestep of that update itself (a ``progress.csv`` row without ``time/*`` values). So:

    - to plot against the timestep of the update a value describes (``train/*`` as well as
      ``diagnostics/*``), use ``diagnostics/timesteps`` from the same row / TensorBoard step as the x
      axis, not the dump step; do not shift by a constant ``n_steps * n_envs``, which is wrong for the
      last point (and for ``log_interval > 1``);
    - to join a ``progress.csv`` row with SB3's ``train/*``, match ``train/n_updates ==
      diagnostics/n_updates`` (SB3 keeps ``train/n_updates`` out of TensorBoard, where the shared step
      of one dump already pairs them);
    - with ``log_interval > 1`` SB3 dumps only every ``log_interval``-th rollout and the logger keeps only
      the latest values, so only the update just before each dump is written there; ``csv_path`` still
      gets one row per diagnosed update, with ``timesteps = T_k``.

    Off-policy, ``T_k`` is the timestep of the ``train()`` call; SB3 dumps at episode ends, at whatever
    ``num_timesteps`` that is, so ``diagnostics/timesteps`` is again the value to plot against.

    Reuse. A ``learn()`` call that starts a fresh run (``reset_num_timesteps=True``, so
    ``num_timesteps == 0`` at ``_on_training_start``) resets this callback as if it were new:
    ``history``, ``last_diagnostics``, ``initial_discretized_entropy`` (the collapse reference, taken again
    from the new run's first policy), the update and rollout counters and the private random generators;
    a child :class:`EntropyCollapseCallback` resets its detector too. A continued run
    (``reset_num_timesteps=False``) keeps all of it: ``history`` grows, ``diagnostics/iteration`` keeps
    counting rollouts from the start of the run (SB3's ``time/iterations`` restarts at 1 in each
    ``learn()`` call), the collapse reference stays that of the first policy. An explicit ``csv_path`` is
    appended to in both cases (a fresh run's rows then start again at small ``timesteps``); with
    ``csv_path="auto"`` the file follows the logger's folder, which SB3 changes for a fresh run that logs
    to TensorBoard (``PPO_1``, ``PPO_2``, ...).

    Cost: two forward passes of the actor on the states and ``n_states * action_dim * n_bins`` CDF
    evaluations per diagnosed update; the training itself is untouched (subsampling and Monte Carlo use
    private random generators, so a seeded run gives the same model with or without this callback).

    :param n_bins: Bins per action dimension for the discretised entropy (>= 2)
    :param n_states: Number of rollout states to use (a seeded random subset); None: all of them
        on-policy, 1024 replay samples off-policy
    :param n_entropy_states: Number of those states used for the discretised entropy (the costly part);
        None: all
    :param update_freq: Diagnose every ``update_freq``-th policy update (the first is always diagnosed);
        None: 1 on-policy, 1000 off-policy (where an update is one ``train()`` call, every ``train_freq``)
    :param n_entropy_samples: Monte Carlo draws per state for the entropy of a squashed Gaussian
    :param csv_path: Append one row per diagnosed update to this CSV file (created with its folder);
        ``"auto"``: ``diagnostics.csv`` in the logger's folder (``logger.get_dir()``, resolved at each
        ``learn()``; SB3's default logger, without ``tensorboard_log`` or ``set_logger``, has a temporary
        folder: read the resolved path from :attr:`csv_path`); None: no CSV
    :param callback_after_update: Callback run after each diagnosed update, e.g.
        :class:`EntropyCollapseCallback`; it reads ``self.parent.last_diagnostics``. If it returns False,
        training stops at the next environment step.
    :param seed: Seed of the private random generators
    :param verbose: Verbosity level: 0 no output, 1 a line per diagnosed update
    """

    def __init__(
        self,
        n_bins: int = 1000,
        n_states: int | None = None,
        n_entropy_states: int | None = None,
        update_freq: int | None = None,
        n_entropy_samples: int = 1,
        csv_path: CsvPath = None,
        callback_after_update: BaseCallback | None = None,
        seed: int = 0,
        verbose: int = 0,
    ) -> None:
        _check_int("n_bins", n_bins, 2)
        _check_int("n_states", n_states, 1, allow_none=True)
        _check_int("n_entropy_states", n_entropy_states, 1, allow_none=True)
        _check_int("update_freq", update_freq, 1, allow_none=True)
        _check_int("n_entropy_samples", n_entropy_samples, 1)
        _check_int("seed", seed, 0)
        super().__init__(callback_after_update, verbose=verbose)
        self.n_bins = int(n_bins)
        self.n_states = n_states
        self.n_entropy_states = n_entropy_states
        self.update_freq = update_freq
        self.n_entropy_samples = n_entropy_samples
        self.seed = seed
        self._csv = _CsvRows(csv_path, _DIAGNOSTIC_FIELDS, "diagnostics.csv")
        self._continue_training = True
        self._reset_run()

    def _reset_run(self) -> None:
        """Forget everything about the previous run (see "Reuse" in the class docstring)."""
        self.last_diagnostics: UpdateDiagnostics | None = None
        self.history: list[UpdateDiagnostics] = []
        # Discretised entropy of the policy before the first update (the reference of EntropyCollapseCallback)
        self.initial_discretized_entropy: float | None = None
        self._snapshot: _Snapshot | None = None
        self._n_rollouts = 0
        self._n_candidate_updates = 0
        self._np_rng = np.random.default_rng(self.seed)
        self._th_rng = th.Generator().manual_seed(self.seed)

    @property
    def csv_path(self) -> str | None:
        """The CSV file written to (with ``"auto"``: None until the callback is initialised)."""
        return self._csv.path

    def _init_callback(self) -> None:
        if not isinstance(self.model, (OnPolicyAlgorithm, OffPolicyAlgorithm)):
            raise TypeError(f"{type(self).__name__} needs an on- or off-policy SB3 algorithm, got {type(self.model)}")
        self._freq = self.update_freq or (1 if isinstance(self.model, OnPolicyAlgorithm) else _DEFAULT_OFF_POLICY_FREQ)
        space = self.model.action_space
        if isinstance(space, spaces.Box) and _box_bounds(space)[0] is None and self.verbose >= 1:
            print(f"{type(self).__name__}: the action space has infinite bounds, no discretised entropy")
        self._csv.open(self.logger.get_dir())

    def _on_training_start(self) -> None:
        self._continue_training = True
        self._snapshot = None
        if self.model.num_timesteps == 0:  # a fresh run (reset_num_timesteps=True): start over
            self._reset_run()
        # The child last: it may stop a continued run at once (EntropyCollapseCallback)
        super()._on_training_start()

    def _on_step(self) -> bool:
        return self._continue_training

    def _on_rollout_end(self) -> None:
        self._n_rollouts += 1
        model = self.model
        if isinstance(model, OffPolicyAlgorithm) and model.num_timesteps <= model.learning_starts:
            return  # no train() follows (OffPolicyAlgorithm.learn)
        self._n_candidate_updates += 1
        if (self._n_candidate_updates - 1) % self._freq != 0:
            return
        self._snapshot = self._take_snapshot()

    def _on_rollout_start(self) -> None:
        self._diagnose()

    def _on_training_end(self) -> None:
        self._diagnose()
        # Values recorded since the logger's last dump (the last update's, SB3's train/* included) would
        # never be written: dump them now.
        if "diagnostics/timesteps" in self.logger.name_to_value:
            self.logger.dump(self.num_timesteps)
        self._csv.flush()

    # -------------------------------------------------------------------------------------------- #
    def _choose(self, n_total: int, n_wanted: int | None) -> np.ndarray | None:
        """A sorted random subset of ``range(n_total)`` of size ``n_wanted``; None: all."""
        if n_wanted is None or n_wanted >= n_total:
            return None
        return np.sort(self._np_rng.choice(n_total, size=n_wanted, replace=False))

    def _rollout_states(self) -> tuple[Any, np.ndarray | None, np.ndarray | None]:
        """Observations, actions and log-probabilities of the rollout (or a replay sample), flattened."""
        model = self.model
        if isinstance(model, OnPolicyAlgorithm):
            buf = model.rollout_buffer
            flat = buf.generator_ready  # get() flattens in place; at _on_rollout_end it normally has not

            def rows(array: np.ndarray) -> np.ndarray:
                return array if flat else array.reshape(-1, *array.shape[2:])

            n_total = buf.buffer_size * buf.n_envs
            index = self._choose(n_total, self.n_states)

            def take(array: np.ndarray) -> np.ndarray:
                return rows(array) if index is None else rows(array)[index]

            obs = (
                {k: take(v) for k, v in buf.observations.items()}
                if isinstance(buf.observations, dict)
                else take(buf.observations)
            )
            return obs, take(buf.actions), take(buf.log_probs).reshape(-1)
        assert isinstance(model, OffPolicyAlgorithm)
        replay = model.replay_buffer
        assert replay is not None
        size = replay.buffer_size if replay.full else replay.pos
        n_total = size * replay.n_envs
        if n_total == 0:
            return None, None, None
        index = self._choose(n_total, self.n_states or _DEFAULT_REPLAY_STATES)
        flat_index = np.arange(n_total) if index is None else index
        steps, envs = flat_index // replay.n_envs, flat_index % replay.n_envs
        raw = replay.observations
        obs = {k: v[steps, envs] for k, v in raw.items()} if isinstance(raw, dict) else raw[steps, envs]
        # The replay buffer stores unnormalised observations (ReplayBuffer._get_samples normalises)
        vec_normalize = model._vec_normalize_env
        return (vec_normalize.normalize_obs(obs) if vec_normalize is not None else obs), None, None

    def _take_snapshot(self) -> _Snapshot | None:
        obs_np, actions_np, log_probs_np = self._rollout_states()
        if obs_np is None:
            return None
        model = self.model
        device = model.device
        obs = obs_as_tensor(obs_np, device)
        n = len(next(iter(obs.values()))) if isinstance(obs, dict) else len(obs)
        entropy_choice = self._choose(n, self.n_entropy_states)
        entropy_index = None if entropy_choice is None else th.as_tensor(entropy_choice, device=device)
        with _eval_mode(model), th.no_grad():
            old = _policy_output(model, obs)
        if self.initial_discretized_entropy is None and old is not None:
            values = _discretized_entropy(_with_params(old, _select(old.params, entropy_index)), self.n_bins)
            if values is not None:
                self.initial_discretized_entropy = values[0]
        actions = old_log_prob = None
        if actions_np is not None and log_probs_np is not None:
            # RolloutBuffer._get_samples hands train() float32 actions (the buffer keeps the space's dtype)
            actions = th.as_tensor(actions_np.astype(np.float32, copy=False), device=device)
            if isinstance(model.action_space, spaces.Discrete):
                actions = actions.long().flatten()  # as in PPO.train / A2C.train
            old_log_prob = th.as_tensor(log_probs_np, device=device)
        return _Snapshot(
            obs=obs,
            entropy_index=entropy_index,
            old=old if old is not None and old.stochastic else None,
            actions=actions,
            old_log_prob=old_log_prob,
            n_updates=model._n_updates,
            timesteps=model.num_timesteps,
            iteration=self._n_rollouts,
        )

    def compute_diagnostics(self, snapshot: _Snapshot) -> UpdateDiagnostics:
        """
        The diagnostics of the update that followed ``snapshot`` (the model now holds the updated policy).

        :param snapshot: What was kept at the end of the rollout
        :return: The diagnostics
        """
        model = self.model
        with _eval_mode(model), th.no_grad():
            new = _policy_output(model, snapshot.obs)
            values: dict[str, Any] = {}
            if new is not None:
                values.update(self._distribution_diagnostics(snapshot, new))
        return UpdateDiagnostics(
            timesteps=snapshot.timesteps, iteration=snapshot.iteration, n_updates=model._n_updates, **values
        )

    def _distribution_diagnostics(self, snapshot: _Snapshot, new: _PolicyOutput) -> dict[str, float]:
        values: dict[str, float] = {}
        discretized = _discretized_entropy(_with_params(new, _select(new.params, snapshot.entropy_index)), self.n_bins)
        if discretized is not None:
            values["discretized_entropy"], values["discretized_entropy_normalized"] = discretized
        if not new.stochastic:
            return values
        params = _to_float64(new.params)
        if snapshot.old is not None:
            kl = kl_divergence(_to_float64(snapshot.old.params), params)
            values["kl_mean"], values["kl_max"] = kl.mean().item(), kl.max().item()
        ent = entropy(params, n_samples=self.n_entropy_samples, generator=self._th_rng).mean().item()
        if new.squash_half_range is not None:
            ent += float(np.log(new.squash_half_range).sum())  # from [-1, 1] to the env's units
        values["entropy"] = ent
        if isinstance(params, GaussianParams):
            values["log_std_mean"] = th.log(params.std).mean().item()
        clip_range = getattr(self.model, "clip_range", None)
        if (
            callable(clip_range)
            and new.sb3_distribution is not None
            and snapshot.actions is not None
            and snapshot.old_log_prob is not None
        ):
            ratio = th.exp(new.sb3_distribution.log_prob(snapshot.actions) - snapshot.old_log_prob)
            # The clip range train() used: _current_progress_remaining is only updated after the next rollout
            epsilon = float(clip_range(self.model._current_progress_remaining))
            values["clip_fraction"] = (th.abs(ratio - 1.0) > epsilon).double().mean().item()
        return values

    def _diagnose(self) -> None:
        snapshot, self._snapshot = self._snapshot, None
        # No update ran since the snapshot (off-policy warm-up, or training stopped mid-rollout)
        if snapshot is None or self.model._n_updates == snapshot.n_updates:
            return
        result = self.compute_diagnostics(snapshot)
        self.last_diagnostics = result
        self.history.append(result)
        for key, value in asdict(result).items():
            if value is not None:
                # timesteps / iteration / n_updates too, in every format: they realign the curves
                self.logger.record(f"diagnostics/{key}", value)
        self._csv.add(asdict(result))
        self._csv.flush()
        if self.verbose >= 1:
            shown = ", ".join(f"{k}={v:.4g}" for k, v in asdict(result).items() if isinstance(v, float))
            print(f"Diagnostics of update {result.iteration} (timestep {result.timesteps}): {shown}")
        if self.callback is not None and not self._on_event():
            self._continue_training = False


def _with_params(output: _PolicyOutput, params: DistributionParams) -> _PolicyOutput:
    return _PolicyOutput(params, output.low, output.high, output.stochastic, output.squash_half_range)


class _eval_mode:
    """Evaluate the policy in eval mode (batch norm, dropout) and restore its mode afterwards."""

    def __init__(self, model: Any) -> None:
        self.policy = model.policy

    def __enter__(self) -> None:
        self.was_training = self.policy.training
        self.policy.set_training_mode(False)

    def __exit__(self, *args: object) -> None:
        self.policy.set_training_mode(self.was_training)


# ------------------------------------------------------------------------------------------------
# Entropy collapse
# ------------------------------------------------------------------------------------------------
class EntropyCollapseWarning(UserWarning):
    """Issued by :class:`EntropyCollapseCallback` when the discretised entropy has collapsed."""


class EntropyCollapseDetector:
    """
    The collapse rule on a sequence of updates, without SB3: collapse is detected at the ``window``-th
    consecutive update whose entropy is below ``fraction * initial`` while the mean return is below
    ``return_threshold`` (a missing return, None, counts as below: nothing has been achieved yet).

    :param fraction: Fraction of the initial entropy, in (0, 1)
    :param window: Number of consecutive updates, >= 1
    :param return_threshold: Collapse counts only while the mean return is below this
    :param initial: Initial entropy; None: the first value passed to :meth:`update`
    """

    def __init__(self, fraction: float, window: int, return_threshold: float = math.inf, initial: float | None = None) -> None:
        _check_real("fraction", fraction)
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction must be in the open interval (0, 1), got {fraction!r}")
        _check_int("window", window, 1)
        _check_real("return_threshold", return_threshold)
        self.fraction = float(fraction)
        self.window = int(window)
        self.return_threshold = float(return_threshold)
        self.reset(initial)

    def reset(self, initial: float | None = None) -> None:
        """
        Start over, as if new (the parameters are kept).

        :param initial: Initial entropy; None: the first value passed to :meth:`update`
        """
        self.initial = initial
        self.n_updates = 0
        self.n_below = 0
        self.collapsed = False
        # 0-based index of the update at which collapse was detected
        self.detected_at: int | None = None

    def update(self, value: float, mean_return: float | None = None) -> bool:
        """
        :param value: Entropy after this update
        :param mean_return: Mean episode return now (None: no episode finished yet)
        :return: True at the update where collapse is detected (once)
        """
        if self.initial is None:
            self.initial = value
        below = value < self.fraction * self.initial and (mean_return is None or mean_return < self.return_threshold)
        self.n_below = self.n_below + 1 if below else 0
        self.n_updates += 1
        if not self.collapsed and self.n_below >= self.window:
            self.collapsed = True
            self.detected_at = self.n_updates - 1
            return True
        return False


class EntropyCollapseCallback(BaseCallback):
    """
    Detect the "cliff of overcommitment": the discretised action entropy stays below ``fraction`` of its
    initial value (the policy before the first update) for ``window`` consecutive diagnosed updates while
    the mean episode return (SB3's ``rollout/ep_rew_mean``, over ``model.ep_info_buffer``) is below
    ``return_threshold``. Then it warns (:class:`EntropyCollapseWarning`), records
    ``diagnostics/collapse_timestep`` (the timestep of the update where the rule fired, see
    :class:`PolicyDiagnosticsCallback`) and, with ``stop_training``, stops training at the next step.

    Use it as the child of a :class:`PolicyDiagnosticsCallback`, which computes the entropy::

        PolicyDiagnosticsCallback(callback_after_update=EntropyCollapseCallback(fraction=0.2, window=5))

    Reuse. A fresh run (``reset_num_timesteps=True``, ``num_timesteps == 0`` at ``_on_training_start``)
    resets the detector, ``collapse_timestep`` and ``collapse_iteration`` (and the parent takes a new
    initial entropy). A continued run (``reset_num_timesteps=False``) keeps them: the run counts as
    collapsed once detected, the consecutive count goes on, and with ``stop_training`` a continued run
    after a detected collapse stops at its first step.

    :param fraction: Fraction of the initial discretised entropy, in (0, 1)
    :param window: Number of consecutive diagnosed updates, >= 1
    :param return_threshold: Collapse counts only while the mean return is below this (default: always)
    :param stop_training: Stop training when collapse is detected
    :param csv_path: Append one row per diagnosed update to this CSV file; ``"auto"``:
        ``entropy_collapse.csv`` in the logger's folder (see :class:`PolicyDiagnosticsCallback`); None: no CSV
    :param verbose: Verbosity level: 0 no output, 1 a line when collapse is detected
    """

    def __init__(
        self,
        fraction: float = 0.5,
        window: int = 5,
        return_threshold: float = math.inf,
        stop_training: bool = False,
        csv_path: CsvPath = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        self.detector = EntropyCollapseDetector(fraction, window, return_threshold)
        self.stop_training = stop_training
        self.collapse_timestep: int | None = None
        self.collapse_iteration: int | None = None
        self._csv = _CsvRows(
            csv_path,
            ["timesteps", "iteration", "discretized_entropy", "initial", "ratio", "mean_return", "n_below", "collapsed"],
            "entropy_collapse.csv",
        )

    @property
    def collapsed(self) -> bool:
        return self.detector.collapsed

    def _init_callback(self) -> None:
        if not isinstance(self.parent, PolicyDiagnosticsCallback):
            raise ValueError(
                f"{type(self).__name__} reads the entropy from a PolicyDiagnosticsCallback: "
                "pass it as PolicyDiagnosticsCallback(callback_after_update=...)"
            )
        self._csv.open(self.logger.get_dir())

    def _on_training_start(self) -> None:
        assert isinstance(self.parent, PolicyDiagnosticsCallback)
        if self.model.num_timesteps == 0:  # a fresh run: start over
            self.detector.reset()
            self.collapse_timestep = self.collapse_iteration = None
        elif self.stop_training and self.detector.collapsed:
            self.parent._continue_training = False  # a continued run after the collapse: stop at once

    def _mean_return(self) -> float | None:
        buffer = self.model.ep_info_buffer
        return float(np.mean([info["r"] for info in buffer])) if buffer else None

    def _on_step(self) -> bool:
        # Called by the parent after each diagnosed update
        assert isinstance(self.parent, PolicyDiagnosticsCallback)
        diagnostics = self.parent.last_diagnostics
        if diagnostics is None or diagnostics.discretized_entropy is None:
            return True
        if self.detector.initial is None:
            self.detector.initial = self.parent.initial_discretized_entropy
        mean_return = self._mean_return()
        fired = self.detector.update(diagnostics.discretized_entropy, mean_return)
        initial = self.detector.initial
        ratio = diagnostics.discretized_entropy / initial if initial else float("nan")
        self.logger.record("diagnostics/entropy_ratio", ratio)
        self.logger.record("diagnostics/entropy_collapsed", int(self.detector.collapsed))
        if fired:
            self.collapse_timestep, self.collapse_iteration = diagnostics.timesteps, diagnostics.iteration
            self.logger.record("diagnostics/collapse_timestep", self.collapse_timestep)
            message = (
                f"Entropy collapse at timestep {self.collapse_timestep} (update {self.collapse_iteration}): "
                f"discretised entropy {diagnostics.discretized_entropy:.4g} < {self.detector.fraction} x initial "
                f"{initial:.4g} for {self.detector.window} updates, mean return {mean_return}"
            )
            warnings.warn(message, EntropyCollapseWarning)
            if self.verbose >= 1:
                print(message + (": stopping training" if self.stop_training else ""))
        self._csv.add(
            {
                "timesteps": diagnostics.timesteps,
                "iteration": diagnostics.iteration,
                "discretized_entropy": diagnostics.discretized_entropy,
                "initial": initial,
                "ratio": ratio,
                "mean_return": mean_return,
                "n_below": self.detector.n_below,
                "collapsed": int(self.detector.collapsed),
            }
        )
        self._csv.flush()
        return not (self.stop_training and self.detector.collapsed)


# ------------------------------------------------------------------------------------------------
# Reward lower bound
# ------------------------------------------------------------------------------------------------
def reward_lower_bound(returns: Iterable[float], n_std: float = 3.0) -> float:
    """
    ``mean(G) - n_std * std(G, ddof=1) / sqrt(n)``: the stopping statistic of the step-size study.

    :param returns: Episode returns, n >= 2
    :param n_std: Number of standard errors below the mean
    :return: The lower bound
    """
    values = np.asarray(list(returns), dtype=np.float64)
    if values.size < 2:
        raise ValueError(f"need at least 2 returns, got {values.size}")
    return float(values.mean() - n_std * values.std(ddof=1) / math.sqrt(values.size))


class StopTrainingOnRewardLowerBound(BaseCallback):
    """
    Stop training once ``mean(G) - 3 std(G, ddof=1) / sqrt(n) >= threshold`` over the last ``n_episodes``
    episode returns G, in the order episodes end (ties across envs by env index). The rule is checked
    after each episode; the timestep and iteration at which it was first met are kept in
    ``threshold_timestep`` / ``threshold_iteration`` (and logged as ``diagnostics/threshold_timestep``
    and ``diagnostics/threshold_iteration``), for "iterations to threshold" plots.

    Returns are read at each ``on_step`` from the episodes that end at this very step,
    ``self.locals["infos"][i]["episode"]`` (written by SB3's ``Monitor`` / ``VecMonitor``; the same
    records SB3 copies into ``model.ep_info_buffer`` just after ``on_step``), taken in env-index order.
    When the rule is met, ``on_step`` returns False at once: training stops exactly at the environment
    step where the threshold was reached, before any further ``train()`` (even when that step is the
    last of a rollout). ``threshold_timestep`` is ``num_timesteps`` at that step (all envs' steps
    counted, as SB3 does), and ``threshold_iteration`` the number of the rollout during which it happened
    (SB3's ``time/iterations`` on-policy, counted from 1; off-policy, the number of ``collect_rollouts``
    calls). Once the rule has been met, every later ``on_step`` returns False (a further ``learn()`` call
    of the same run stops at its first step).

    Reuse. A fresh run (``reset_num_timesteps=True``, ``num_timesteps == 0`` at ``_on_training_start``)
    starts over: the returns, the iteration count, ``reached``, ``lower_bound`` and the threshold
    timestep and iteration are reset. A continued run (``reset_num_timesteps=False``) keeps them: the last
    ``n_episodes`` returns span the ``learn()`` calls, and a run that reached the threshold stops at once.

    :param threshold: Return threshold
    :param n_episodes: Number of most recent episodes, >= 2
    :param csv_path: Append one row per finished episode to this CSV file; ``"auto"``:
        ``reward_lower_bound.csv`` in the logger's folder (see :class:`PolicyDiagnosticsCallback`); None:
        no CSV
    :param verbose: Verbosity level: 0 no output, 1 a line when the threshold is reached
    """

    def __init__(self, threshold: float, n_episodes: int = 100, csv_path: CsvPath = None, verbose: int = 0) -> None:
        _check_real("threshold", threshold)
        _check_int("n_episodes", n_episodes, 2)
        super().__init__(verbose=verbose)
        self.threshold = float(threshold)
        self.n_episodes = int(n_episodes)
        self.returns: deque[float] = deque(maxlen=self.n_episodes)
        self._csv = _CsvRows(
            csv_path,
            ["timesteps", "iteration", "episode_return", "n_returns", "mean", "std", "lower_bound", "reached"],
            "reward_lower_bound.csv",
        )
        self._reset_run()

    def _reset_run(self) -> None:
        self.returns.clear()
        self.lower_bound = float("nan")
        self.reached = False
        self.threshold_timestep: int | None = None
        self.threshold_iteration: int | None = None
        self._iteration = 0

    def _init_callback(self) -> None:
        self._csv.open(self.logger.get_dir())

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:  # a fresh run (reset_num_timesteps=True)
            self._reset_run()

    def _on_rollout_start(self) -> None:
        self._iteration += 1

    def _on_step(self) -> bool:
        if not self.reached:
            infos: Sequence[dict[str, Any]] = self.locals.get("infos", ())
            new = [info["episode"] for info in infos if isinstance(info.get("episode"), Mapping)]
            self._consume(new, self.num_timesteps)
            if self.reached:
                self._csv.flush()
        return not self.reached

    def _on_rollout_end(self) -> None:
        self._csv.flush()

    def _on_training_end(self) -> None:
        self._csv.flush()

    def _consume(self, episodes: Sequence[Mapping[str, Any]], timestep: int) -> None:
        """Add the returns of ``episodes`` (in this order) and apply the rule after each one."""
        for episode in episodes:
            if self.reached:  # later episodes of the stopping step are not used
                break
            self.returns.append(float(episode["r"]))
            n = len(self.returns)
            mean = float(np.mean(self.returns))
            std = float(np.std(self.returns, ddof=1)) if n >= 2 else float("nan")
            if n == self.n_episodes:
                self.lower_bound = reward_lower_bound(self.returns)
                if self.lower_bound >= self.threshold:
                    self.reached = True
                    self.threshold_timestep, self.threshold_iteration = timestep, self._iteration
                    self.logger.record("diagnostics/threshold_timestep", timestep)
                    self.logger.record("diagnostics/threshold_iteration", self._iteration)
                    if self.verbose >= 1:
                        print(
                            f"Return lower bound {self.lower_bound:.4g} >= {self.threshold} at timestep {timestep} "
                            f"(iteration {self._iteration}): stopping training"
                        )
            self._csv.add(
                {
                    "timesteps": timestep,
                    "iteration": self._iteration,
                    "episode_return": episode["r"],
                    "n_returns": n,
                    "mean": mean,
                    "std": std,
                    "lower_bound": self.lower_bound if n == self.n_episodes else None,
                    "reached": int(self.reached),
                }
            )
        if episodes and not math.isnan(self.lower_bound):
            self.logger.record("diagnostics/return_lower_bound", self.lower_bound)
