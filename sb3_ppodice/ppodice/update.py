"""
PPODICE's update: PPO's ``train()``, copied once with every change marked ``# PPODICE:``, and the regulariser's part
of it: the discriminator's setup, learning rate and step budget, its health check and the recycling of its dormant
units before the update, lambda, and the per-minibatch step (K discriminator steps, then the term whose gradient is
``lambda * dD_hat/dtheta``).

A mixin of :class:`~sb3_ppodice.ppodice.ppodice.PPODICE`, which owns the attributes it reads.
"""

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.utils import explained_variance
from torch import nn
from torch.nn import functional as F

from sb3_ppodice.ppodice.chain import ChainRule
from sb3_ppodice.ppodice.disc_inputs import cat_obs
from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer
from sb3_ppodice.ppodice.discriminator import DiscBatch, Discriminator, action_representation
from sb3_ppodice.ppodice.divergences import adaptive_lambda, swap_coefficients, target_lambda_update
from sb3_ppodice.ppodice.regularizer import PolicySample, pathwise_surrogate, score_function_surrogate, uses_score_function
from sb3_ppodice.ppodice.settings import (
    ESS_WARNING,
    TARGET_LAMBDA_BOUNDS,
    auto_disc_lr_factor,
    fan_in_scale,
    per_sample_disc_lr_factor,
)


@dataclass
class DiceLogs:
    """Per-minibatch values of one update, averaged into ``train/*``."""

    disc_losses: list[float] = field(default_factory=list)
    minibatch_divergences: list[float] = field(default_factory=list)
    lambdas: list[float] = field(default_factory=list)
    regularizer_losses: list[float] = field(default_factory=list)


class DiceUpdate(ChainRule):
    """PPO's update with the regulariser's steps (a mixin of PPODICE)."""

    divergence: str
    dice_lambda: float | str
    lambda_quantile: float
    n_disc_steps: int
    disc_lr_factor: float | str
    disc_lr_schedule: str
    disc_gamma: float | None
    disc_recycle_threshold: float | None
    target_lambda: float
    target_divergence: float
    disc_fan_in_reference: int | None
    disc_net_arch: list[int]
    disc_activation_fn: type[nn.Module]
    disc_ortho_coef: float
    disc_max_grad_norm: float
    disc_weight_decay: float
    disc_output_penalty: float
    disc_features_extractor_class: type[nn.Module] | None
    disc_features_extractor_kwargs: dict[str, Any] | None
    discriminator: Discriminator
    disc_optimizer: th.optim.Adam
    disc_trainer: DiscriminatorTrainer
    _health_generator: th.Generator
    _recycle_generator: th.Generator
    _warned_dead_discriminator: bool
    _warned_uncalibrated: bool

    def _setup_regularizer(self) -> None:
        """The regulariser's random streams, the discriminator and its trainer (the last step of ``_setup_model``)."""
        # Private random streams: the global torch stream drives PPO's sampling and the global numpy stream
        # its minibatch permutation; neither may move because of the regulariser (lambda = 0 equals PPO).
        seed = self.seed if self.seed is not None else int(np.random.SeedSequence().entropy % (2**63))  # type: ignore[operator]
        self._dice_generator = th.Generator(device=self.device)
        self._dice_generator.manual_seed(seed)
        # The health check draws its a0 and a' from a stream of its own, so that measuring changes no update.
        self._health_generator = th.Generator(device=self.device)
        self._health_generator.manual_seed(seed + 1)
        # and the recycling of dormant units its own, for the same reason
        self._recycle_generator = th.Generator(device=self.device)
        self._recycle_generator.manual_seed(seed + 2)
        self._dice_np_rng = np.random.default_rng(seed)
        fork_devices = [self.device.index or 0] if self.device.type == "cuda" else []
        with th.random.fork_rng(devices=fork_devices):
            th.manual_seed(seed)
            self.discriminator = Discriminator(
                self._disc_observation_space(),
                self.action_space,
                net_arch=self.disc_net_arch,
                activation_fn=self.disc_activation_fn,
                features_extractor_class=self.disc_features_extractor_class,  # type: ignore[arg-type]
                features_extractor_kwargs=self.disc_features_extractor_kwargs,
                normalize_images=self.policy.normalize_images,
                state_only=self.divergence_estimator == "chain",
            ).to(self.device)
        self.disc_trainer = DiscriminatorTrainer(
            self.discriminator,
            learning_rate=self._disc_learning_rate(),
            divergence=self.divergence,
            gamma=self.dice_gamma,
            ortho_coef=self.disc_ortho_coef,
            max_grad_norm=self.disc_max_grad_norm,
            weight_decay=self.disc_weight_decay,
            output_penalty=self.disc_output_penalty,
        )
        self.disc_optimizer = self.disc_trainer.optimizer
        self._warned_dead_discriminator = False
        self._warned_uncalibrated = False

    def _disc_learning_rate(self) -> float:
        """
        c times the policy's learning rate at the current progress (``"follow"``) or at the start (``"constant"``).

        SB3's ``_current_progress_remaining`` ends slightly below 0 whenever the total number of steps is not a
        multiple of the rollout size, and a ``lin_`` schedule is then negative: gradient ascent for the
        discriminator's last update, and ``th.optim.Adam`` refuses it when ``load()`` rebuilds the trainer.
        Progress is therefore clamped to ``[0, 1]`` here (PPO's own optimizer keeps SB3's behaviour).
        """
        progress = min(max(self._current_progress_remaining, 0.0), 1.0) if self.disc_lr_schedule == "follow" else 1.0
        return self.disc_lr_factor_value * float(self.lr_schedule(progress))

    @property
    def dice_gamma(self) -> float:
        """The discount of the visitation distributions the divergence compares: ``disc_gamma``, else ``gamma``."""
        return float(self.gamma) if getattr(self, "disc_gamma", None) is None else float(self.disc_gamma)  # type: ignore[arg-type]

    @property
    def n_minibatches(self) -> int:
        """Minibatches per epoch: ``ceil(n_steps * n_envs / batch_size)`` (SB3's last minibatch may be smaller)."""
        return -(-self.n_steps * self.n_envs // self.batch_size)

    @property
    def disc_steps_per_update(self) -> int:
        """Discriminator Adam steps per update: ``n_epochs * n_minibatches * n_disc_steps`` (without early stopping)."""
        return self.n_epochs * self.n_minibatches * self.n_disc_steps

    @property
    def disc_fan_in(self) -> int:
        """The widest fan-in of the discriminator's MLP layers (its input, or a hidden width; a CNN trunk is not counted)."""
        return max(lin.in_features for lin in self.discriminator.linears)

    @property
    def disc_lr_factor_value(self) -> float:
        """
        c as used: ``disc_lr_factor``; for ``"auto"`` ``DISC_STEP_BUDGET / (lr(1) * n_epochs * n_minibatches * K)``
        times ``min(1, 64 / disc_fan_in)``, for ``"per_sample"`` ``PER_SAMPLE_DISC_LR_BUDGET / (lr(1) * n_epochs *
        K)``.
        """
        if isinstance(self.disc_lr_factor, str):
            initial = float(self.lr_schedule(1.0))
            if not initial > 0:
                # a zero schedule (rl-zoo3's enjoy loads with lr_schedule = 0): the discriminator does not move either
                return 0.0
            if self.disc_lr_factor == "per_sample":
                return per_sample_disc_lr_factor(initial, self.n_epochs, self.n_disc_steps)
            c = auto_disc_lr_factor(initial, self.n_epochs, self.n_disc_steps, self.n_minibatches)
            return c * fan_in_scale(self.disc_fan_in, self.disc_fan_in_reference)
        return float(self.disc_lr_factor)

    def _rollout_divergence(self) -> float:
        """The divergence estimate over the whole rollout, with the updated policy and discriminator."""
        if self.divergence_estimator == "chain":
            return self._chain_rollout_divergence()
        return float(self.disc_trainer.estimate(self._rollout_batch(), need_rep_grad=False).estimate)

    def _check_discriminator_health(self) -> None:
        """
        Before the update, on the fresh rollout (``theta = theta_old``, true divergence 0): the held-out
        estimate, the active units, and one warning when the discriminator is dead.
        """
        self.rollout_buffer.prepare()
        if self.divergence_estimator == "chain":
            batch = self._chain_rollout_batch(update_stats=True)
        else:
            batch = self._rollout_batch(self._health_generator, update_stats=True)
        health = self.disc_trainer.health(batch)
        self.logger.record("train/divergence_heldout", health.estimate)
        self.logger.record("train/disc_active_fraction", health.active_fraction)
        self.logger.record("train/divergence_ess", health.ess)
        if self.disc_recycle_threshold is not None:
            recycled = self.disc_trainer.recycle_(health.unit_scores, self.disc_recycle_threshold, self._recycle_generator)
            self.logger.record("train/disc_recycled", recycled)
        if health.dead and not self._warned_dead_discriminator:
            self._warned_dead_discriminator = True
            why = f"{health.dead_layers} hidden layer(s) without an active unit" if health.dead_layers else "a constant output"
            warnings.warn(
                f"PPODICE: the discriminator is dead at timestep {self.num_timesteps} ({why} on the rollout): the "
                "divergence estimate is constant and the regulariser no longer acts. Watch train/disc_active_fraction "
                "and train/divergence_heldout; a smaller disc_lr_factor or n_disc_steps, or another disc_activation_fn, "
                "may keep it alive.",
                RuntimeWarning,
                stacklevel=2,
            )
        if health.ess < ESS_WARNING and not self._warned_uncalibrated:
            self._warned_uncalibrated = True
            warnings.warn(
                f"PPODICE: at timestep {self.num_timesteps} the held-out divergence estimate ({health.estimate:.3g}, "
                f"true value 0) rests on {health.ess:.2%} of the rollout's transitions (train/divergence_ess, "
                f"below {ESS_WARNING:.0%}): the discriminator's output on a few rare states has drifted from the rest, "
                "so the estimate, and lambda where it follows the estimate, say little about the policy. On episodic "
                "tasks with long episodes these are usually the reset states after a termination (docs/defaults.md, "
                '"Calibration: the estimate on rare states").',
                RuntimeWarning,
                stacklevel=2,
            )

    def train(self) -> None:
        """
        Update policy using the currently gathered rollout buffer.

        Copied once from :meth:`stable_baselines3.PPO.train`; every change is marked ``# PPODICE:`` (the
        ``dice_lambda=0.0`` bit-identity test guards against drift).
        """
        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        # Update optimizer learning rate
        self._update_learning_rate(self.policy.optimizer)
        # PPODICE: the discriminator's rate is c times the policy's (current or initial) rate.
        disc_lr = self._disc_learning_rate()
        self.disc_trainer.set_learning_rate(disc_lr)
        score_function = uses_score_function(self.action_space)
        # PPODICE: how the discriminator reads this update's actions, then its health on the fresh rollout
        self._prepare_regularizer()
        fixed_lambda = self._update_lambda()
        # Compute current clip range
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        # Optional: clip range for the value function
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]

        entropy_losses = []
        pg_losses, value_losses = [], []
        clip_fractions = []
        # PPODICE: our logs
        dice_logs = DiceLogs()

        continue_training = True
        # train for n_epochs epochs
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            # Do a complete pass on the rollout buffer
            for rollout_data in self.rollout_buffer.get(self.batch_size):
                actions = rollout_data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    # Convert discrete action from float to long
                    actions = rollout_data.actions.long().flatten()

                # PPODICE: evaluate_actions that also hands back a0 ~ pi_theta(.|s) in "rollout" mode
                values, log_prob, entropy, sample_0, distribution = self._evaluate_with_distribution(
                    rollout_data.observations, actions
                )
                values = values.flatten()
                # Normalize advantage
                advantages = rollout_data.advantages
                # Normalization does not make sense if mini batchsize == 1, see GH issue #325
                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

                # ratio between old and new policy, should be one at the first iteration
                ratio = th.exp(log_prob - rollout_data.old_log_prob)

                # clipped surrogate loss
                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -th.min(policy_loss_1, policy_loss_2).mean()

                # Logging
                pg_losses.append(policy_loss.item())
                clip_fraction = th.mean((th.abs(ratio - 1) > clip_range).float()).item()
                clip_fractions.append(clip_fraction)

                if self.clip_range_vf is None:
                    # No clipping
                    values_pred = values
                else:
                    # Clip the difference between old and new value
                    # NOTE: this depends on the reward scaling
                    values_pred = rollout_data.old_values + th.clamp(
                        values - rollout_data.old_values, -clip_range_vf, clip_range_vf
                    )
                # Value loss using the TD(gae_lambda) target
                value_loss = F.mse_loss(rollout_data.returns, values_pred)
                value_losses.append(value_loss.item())

                # Entropy loss favor exploration
                if entropy is None:
                    # Approximate entropy when no analytical form
                    entropy_loss = -th.mean(-log_prob)
                else:
                    entropy_loss = -th.mean(entropy)

                entropy_losses.append(entropy_loss.item())

                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss

                # PPODICE: K discriminator steps on the detached samples, then lambda * D_hat(theta; psi fixed)
                regularizer = self._regularizer_step(
                    rollout_data, sample_0, advantages, fixed_lambda, score_function, dice_logs, ratio, distribution
                )
                if regularizer is not None:
                    loss = loss + regularizer

                # Calculate approximate form of reverse KL Divergence for early stopping
                # see issue #417: https://github.com/DLR-RM/stable-baselines3/issues/417
                # and discussion in PR #419: https://github.com/DLR-RM/stable-baselines3/pull/419
                # and Schulman blog: http://joschu.net/blog/kl-approx.html
                with th.no_grad():
                    log_ratio = log_prob - rollout_data.old_log_prob
                    approx_kl_div = th.mean((th.exp(log_ratio) - 1) - log_ratio).cpu().numpy()
                    approx_kl_divs.append(approx_kl_div)

                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break

                # Optimization step
                self.policy.optimizer.zero_grad()
                loss.backward()
                # Clip grad norm
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())

        # Logs
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if self.clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)
        # PPODICE: the divergence over the whole rollout after the update, and the per-minibatch values
        self._finish_regularizer(dice_logs, disc_lr)

    def _prepare_regularizer(self) -> None:
        """Before the first step: the action scale, the rollout policy's distribution (chain rule), the health check."""
        self._set_disc_action_scale()
        if self.divergence_estimator == "chain":
            self._store_old_distribution()  # for the closed-form policy KL of every minibatch
        self._check_discriminator_health()

    def _finish_regularizer(self, dice_logs: DiceLogs, disc_lr: float) -> None:
        """After the update: the divergence over the whole rollout, the next target-mode lambda, the regulariser's logs."""
        divergence = self._rollout_divergence()
        self.logger.record("train/divergence", divergence)
        if self.divergence_estimator == "chain":
            self.logger.record("train/divergence_state", self._last_state_divergence)
            self.logger.record("train/policy_kl", self._last_policy_kl)
        if self.dice_lambda == "target":
            self.target_lambda = target_lambda_update(
                self.target_lambda, divergence, self.target_divergence, TARGET_LAMBDA_BOUNDS
            )
        self.logger.record("train/divergence_minibatch", float(np.mean(dice_logs.minibatch_divergences)))
        self.logger.record("train/dice_lambda", float(np.mean(dice_logs.lambdas)))
        self.logger.record("train/discriminator_loss", float(np.mean(dice_logs.disc_losses)))
        self.logger.record("train/regularizer_loss", float(np.mean(dice_logs.regularizer_losses)))
        self.logger.record("train/disc_learning_rate", disc_lr)

    def _update_lambda(self) -> float | None:
        """This update's lambda: ``None`` for the per-minibatch ``"adaptive"`` one, else a fixed or the target-mode value."""
        if self.dice_lambda == "adaptive":
            return None
        if self.dice_lambda == "target":
            return float(self.target_lambda)
        return float(self.dice_lambda)

    def _regularizer_step(
        self,
        rollout_data: Any,
        sample_0: PolicySample | None,
        advantages: th.Tensor,
        fixed_lambda: float | None,
        score_function: bool,
        logs: DiceLogs,
        ratio: th.Tensor | None = None,
        distribution: Distribution | None = None,
    ) -> th.Tensor | None:
        """
        Train the discriminator on this minibatch and return a policy-loss term whose gradient is
        ``lambda * dD_hat/dtheta``, flowing only through the sampled ``a0`` and ``a'`` (the chain rule: through the
        ratios and the closed-form KL, from PPO's ``ratio`` and ``distribution`` of the same pass); ``None`` when
        lambda is fixed at 0, so the PPO loss is untouched.
        """
        if self.divergence_estimator == "chain":
            assert ratio is not None
            return self._chain_regularizer_step(rollout_data, ratio, distribution, advantages, fixed_lambda, logs)
        obs = rollout_data.observations
        n = rollout_data.advantages.shape[0]
        if sample_0 is None:
            obs_0 = self._initial_observations(obs, n)
            sample_0 = self._sample(obs_0)
        else:
            obs_0 = obs
        sample_next = self._sample(rollout_data.next_observations)
        rep = self._scaled_rep(action_representation(self.action_space, rollout_data.actions))
        n0 = sample_0.rep.shape[0]
        inputs_0, inputs, inputs_next = self._disc_blocks(obs_0, obs, rollout_data.next_observations, sample_0, sample_next)
        batch = DiscBatch(
            cat_obs([inputs_0, inputs, inputs_next]),
            th.cat([sample_0.rep.detach(), rep, sample_next.rep.detach()]),
            n0,
            n,
        )
        logs.disc_losses.append(self.disc_trainer.train_steps(batch, self.n_disc_steps))

        lam = adaptive_lambda(advantages, self.lambda_quantile) if fixed_lambda is None else fixed_lambda
        need_grad = fixed_lambda != 0.0
        est = self.disc_trainer.estimate(batch, need_rep_grad=need_grad and not score_function)
        divergence = float(est.estimate)
        logs.minibatch_divergences.append(divergence)
        logs.lambdas.append(float(lam))
        logs.regularizer_losses.append(float(lam) * divergence)
        if not need_grad:
            return None
        if score_function:
            # Multi*: score function with the swap baseline (each row's action replaced by its redraw)
            assert sample_0.redraw is not None and sample_next.redraw is not None
            coefs = swap_coefficients(
                self.divergence,
                est.g[:n0],
                est.g[n0 : n0 + n],
                est.g[n0 + n :],
                self.disc_trainer.outputs(inputs_0, sample_0.redraw),
                self.disc_trainer.outputs(inputs_next, sample_next.redraw),
                self.dice_gamma,
            )
            surrogate = score_function_surrogate(sample_0, coefs.coef0) + score_function_surrogate(
                sample_next, coefs.coef_next
            )
        else:
            assert est.d_rep is not None
            surrogate = pathwise_surrogate(sample_0, est.d_rep[:n0]) + pathwise_surrogate(sample_next, est.d_rep[n0 + n :])
        return lam * surrogate

    def _chain_regularizer_step(
        self,
        rollout_data: Any,
        ratio: th.Tensor,
        distribution: Distribution | None,
        advantages: th.Tensor,
        fixed_lambda: float | None,
        logs: DiceLogs,
    ) -> th.Tensor | None:
        """The chain rule's minibatch step: K steps of the state-only discriminator, then ``lambda`` times the term."""
        if distribution is None:  # a policy with its own evaluate_actions: one more pass for the closed-form KL
            distribution = self.policy.get_distribution(rollout_data.observations)
        batch, kl = self._chain_minibatch(rollout_data, ratio, distribution)
        logs.disc_losses.append(self.disc_trainer.train_steps(batch, self.n_disc_steps))
        lam = adaptive_lambda(advantages, self.lambda_quantile) if fixed_lambda is None else fixed_lambda
        divergence, surrogate = self._chain_surrogate(batch, ratio, kl)
        logs.minibatch_divergences.append(divergence)
        logs.lambdas.append(float(lam))
        logs.regularizer_losses.append(float(lam) * divergence)
        if fixed_lambda == 0.0:
            return None
        return lam * surrogate
