"""
:class:`PolicyDiagnosticsCallback`: exact KL(old || new) over the rollout, clip fraction after the whole update,
entropy, discretised action entropy and mean log std, for every (or every ``update_freq``-th) policy update; PPO,
PPODICE, A2C, and SAC / TD3 where each quantity applies.
"""

from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, EventCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.utils import obs_as_tensor

from sb3_ppodice.common.callbacks.rows import CsvPath, CsvRows
from sb3_ppodice.common.ranges import Range, check_number
from sb3_ppodice.common.distributions import (
    GaussianParams,
    entropy,
    kl_divergence,
)
from sb3_ppodice.common.readout import (
    PolicyOutput,
    box_bounds,
    discretized_entropy,
    eval_mode,
    policy_output,
    select_states,
    to_float64,
    with_params,
)

__all__ = ["PolicyDiagnosticsCallback", "UpdateDiagnostics"]

# Replay-buffer states used off-policy when ``n_states`` is None, and the default ``update_freq`` there
# (an off-policy "update" is one train() call, i.e. every ``train_freq`` steps).
_DEFAULT_REPLAY_STATES = 1024
_DEFAULT_OFF_POLICY_FREQ = 1000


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
    old: PolicyOutput | None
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

    The values of update ``k`` are computed after it (at the next ``_on_rollout_start``, or at
    ``_on_training_end`` for the last one) and land in the logger dump one rollout later, next to SB3's own
    ``train/*`` values of the same update: plot against ``diagnostics/timesteps``. ``docs/diagnostics.md`` gives
    the timing, where the values land (``progress.csv``, TensorBoard, ``log_interval > 1``) and what a second
    ``learn()`` call resets.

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
        check_number("n_bins", n_bins, Range(2, integer=True))
        check_number("n_states", n_states, Range(1, integer=True), allow_none=True)
        check_number("n_entropy_states", n_entropy_states, Range(1, integer=True), allow_none=True)
        check_number("update_freq", update_freq, Range(1, integer=True), allow_none=True)
        check_number("n_entropy_samples", n_entropy_samples, Range(1, integer=True))
        check_number("seed", seed, Range(0, integer=True))
        super().__init__(callback_after_update, verbose=verbose)
        self.n_bins = int(n_bins)
        self.n_states = n_states
        self.n_entropy_states = n_entropy_states
        self.update_freq = update_freq
        self.n_entropy_samples = n_entropy_samples
        self.seed = seed
        self._csv = CsvRows(csv_path, _DIAGNOSTIC_FIELDS, "diagnostics.csv")
        self._continue_training = True
        self._reset_run()

    def _reset_run(self) -> None:
        """Forget everything about the previous run (docs/diagnostics.md, "A second learn() call")."""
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
        if isinstance(space, spaces.Box) and box_bounds(space)[0] is None and self.verbose >= 1:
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
        # never be written: dump them now, in a row labelled with its timestep like SB3's own dumps.
        if "diagnostics/timesteps" in self.logger.name_to_value:
            self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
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
        with eval_mode(model), th.no_grad():
            old = policy_output(model, obs)
        if self.initial_discretized_entropy is None and old is not None:
            values = discretized_entropy(with_params(old, select_states(old.params, entropy_index)), self.n_bins)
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
        with eval_mode(model), th.no_grad():
            new = policy_output(model, snapshot.obs)
            values: dict[str, Any] = {}
            if new is not None:
                values.update(self._distribution_diagnostics(snapshot, new))
        return UpdateDiagnostics(
            timesteps=snapshot.timesteps, iteration=snapshot.iteration, n_updates=model._n_updates, **values
        )

    def _distribution_diagnostics(self, snapshot: _Snapshot, new: PolicyOutput) -> dict[str, float]:
        values: dict[str, float] = {}
        discretized = discretized_entropy(with_params(new, select_states(new.params, snapshot.entropy_index)), self.n_bins)
        if discretized is not None:
            values["discretized_entropy"], values["discretized_entropy_normalized"] = discretized
        if not new.stochastic:
            return values
        params = to_float64(new.params)
        if snapshot.old is not None:
            kl = kl_divergence(to_float64(snapshot.old.params), params)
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
