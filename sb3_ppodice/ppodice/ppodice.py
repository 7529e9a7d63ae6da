"""PPO-DICE: PPO with an off-policy divergence regulariser on state-action visitation distributions."""

from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_ppodice.common.model_zip import check_model_zip, saved_file
from sb3_ppodice.common.ranges import check_range
from sb3_ppodice.ppodice.buffers import DiceDictRolloutBuffer, DiceRolloutBuffer
from sb3_ppodice.ppodice.update import DiceUpdate
from sb3_ppodice.ppodice.discriminator import Discriminator
from sb3_ppodice.ppodice.persistence import (
    check_ppodice_data,
    legacy_load_kwargs,
    load_ppo,
    ppo_params,
    restore_legacy_settings,
)
from sb3_ppodice.ppodice.moved_names import moved_attribute
from sb3_ppodice.ppodice.policies import CnnPolicy, MlpPolicy, MultiInputPolicy
from sb3_ppodice.ppodice.settings import (
    TARGET_LAMBDA_INIT,
    DISC_FAN_IN_REFERENCE,
    check_dice_params,
    check_spaces,
    resolve_disc_input,
    resolve_divergence_estimator,
)

SelfPPODICE = TypeVar("SelfPPODICE", bound="PPODICE")


class PPODICE(DiceUpdate, PPO):
    """
    PPO-DICE: Proximal Policy Optimization with an off-policy, adversarially learned divergence between the
    discounted state-action visitation distributions of the new and the old policy.

    Paper: Touati, Zhang, Pineau, Vincent, "Stable Policy Optimization via Off-Policy Divergence
    Regularization", UAI 2020, https://arxiv.org/abs/2003.04108

    Per epoch and minibatch (paper Algorithm 1): draw ``a0 ~ pi_theta(.|s0)`` and ``a' ~ pi_theta(.|s')``, take
    ``n_disc_steps`` discriminator steps on ``-D_hat``, then one policy step on
    ``PPO loss + lambda * D_hat(theta)``. The defaults differ from the paper in three places, each measured
    (``docs/defaults.md``): the discriminator's learning rate holds its Adam movement per update fixed across
    recipes (``disc_lr_factor="auto"``), dormant discriminator units are recycled (``disc_recycle_threshold``),
    and lambda is one value per update that holds the divergence near ``target_divergence``
    (``dice_lambda="target"``); K is 1, as the authors ran. The paper's stated values are
    ``dice_lambda="adaptive", n_disc_steps=5, disc_lr_factor=10.0, disc_recycle_threshold=None``; the authors' code
    as it ran used ``dice_lambda="adaptive", n_disc_steps=1, disc_lr_factor=1.0, disc_lr_schedule="constant",
    disc_recycle_threshold=None`` (see the README).

    All PPO parameters are accepted unchanged (see :class:`stable_baselines3.PPO`); the new ones:

    :param divergence: ``"kl"`` (Donsker-Varadhan form, the paper's choice) or ``"chi2"`` (Pearson chi-square)
    :param dice_lambda: ``"target"`` (one lambda per update, doubled when the update's divergence estimate is
        above ``1.5 * target_divergence`` and halved when below ``target_divergence / 1.5``, as PPO's adaptive-KL
        variant does with beta; it starts at 0.1 and stays in ``[0.01, 100]``), ``"adaptive"`` (the paper's: per
        minibatch, the ``lambda_quantile`` of ``|A_hat|`` as it enters the clipped loss) or a fixed float >= 0.
        ``0.0`` leaves the policy update bit-identical to PPO while the discriminator still trains and logs the
        divergence ("PPO + divergence monitor")
    :param lambda_quantile: Quantile in ``(0, 1]`` for the adaptive lambda (paper: 0.9)
    :param n_disc_steps: K, discriminator steps per policy step (paper: 5, the authors ran 1)
    :param disc_lr_factor: c, discriminator learning rate = c * the policy's learning rate (paper: 10), or
        ``"auto"``: the c for which the discriminator's Adam steps of one update move it by the same amount on every
        recipe, ``c = 0.15 / (lr(1) * n_epochs * n_minibatches * n_disc_steps)`` (Adam moves each weight by about
        its learning rate per step, whatever the batch: 1.5625 / K on the paper's MuJoCo recipe, 1.5 on the zoo's
        CartPole at K = 5), times ``min(1, 64 / disc_fan_in)`` where the discriminator's widest MLP layer reads more
        than 64 inputs (4.69 instead of 37.5 on the paper's Atari recipe with ``disc_input="policy_features"``), or
        ``"per_sample"``: version 0.1's "auto", ``c = 0.15 / (lr(1) * n_epochs * K)`` (the paper's 10 on its MuJoCo
        recipe)
    :param disc_lr_schedule: ``"follow"`` the policy's schedule or keep c * the initial rate ``"constant"``
        (what the authors ran)
    :param disc_net_arch: Hidden layers of the discriminator MLP (default ``[64, 64]``; ``[]`` is linear in the
        discriminator's features, with no hidden units to count or recycle)
    :param disc_activation_fn: Activation of the discriminator MLP
    :param disc_ortho_coef: Weight of the orthogonality penalty ``sum ||W W^T o (1 - I)||_F^2`` on its weights
    :param disc_max_grad_norm: Gradient-norm clip for the discriminator
    :param disc_weight_decay: Decoupled weight decay on the discriminator's weights (as ``torch.optim.AdamW``)
    :param disc_output_penalty: ``alpha`` of a penalty ``alpha * mean(g^2)`` on the discriminator's outputs in its
        steps (not in the estimate). The DV objective barely sees a level shared by the states of one stretch of
        trajectory, so on rare states (the reset state after a termination, once episodes are long) the output
        drifts until a few transitions rule the estimate; the penalty holds those directions near 0
        (docs/defaults.md, "Calibration: the estimate on rare states"). 0 (the default): no penalty
    :param initial_states: ``"rollout"`` (each rollout state serves as an initial state, as the authors ran)
        or ``"episode_starts"`` (a FIFO of episode-start observations kept across rollouts)
    :param disc_features_extractor_class: The discriminator's own features extractor (default: flatten,
        ``NatureCNN`` for images, ``CombinedExtractor`` for Dict observations)
    :param disc_features_extractor_kwargs: Its keyword arguments
    :param initial_states_capacity: Size of the episode-start FIFO (``initial_states="episode_starts"``)
    :param target_divergence: The divergence per update that ``dice_lambda="target"`` holds (> 0)
    :param disc_input: What the discriminator reads: ``"observation"`` (its own features extractor on the
        observations, the authors' design; a separate Nature CNN for images), ``"policy_features"`` (the policy's
        actor features, detached and standardised by running statistics, ``disc_feature_rms``, saved with the model:
        an MLP on them, far cheaper on images) or ``"auto"`` (default): ``"policy_features"`` where the observations
        hold an image and the discriminator is given no features extractor (class or kwargs) of its own, else
        ``"observation"``. The model's ``disc_input`` holds the resolved value once it is set up
    :param disc_recycle_threshold: Before each update, recycle the discriminator's hidden units whose activity on
        the fresh rollout is at most this fraction of their layer's mean (ReDo, Sokar et al. 2023: fresh incoming
        weights, zero outgoing weights, reset Adam moments; logged as ``train/disc_recycled``), in ``[0, 1)``;
        ``None`` recycles nothing (the paper and the authors)
    :param disc_gamma: The discount of the visitation distributions the divergence compares, in ``[0, 1)``; ``None``
        (default) uses ``gamma``, as the paper does. Set it to train PPO with undiscounted returns (``gamma=1``) and a
        discounted divergence
    :param disc_fan_in_reference: With ``disc_lr_factor="auto"``, the widest fan-in of the discriminator's MLP layers
        at which c is unscaled (default 64, the width the budget was measured at); a wider layer scales c by
        ``reference / fan_in``. ``None`` turns the rule off (what zips saved before it get)
    :param disc_action_scale: How the discriminator reads Box actions: ``"none"`` (default: as they are) or
        ``"policy_std"``: divided, per dimension, by the rollout policy's standard deviation (its mean over the
        rollout's states), set at the start of each update and fixed within it. A fixed invertible map of the
        actions leaves the divergence unchanged; it keeps the discriminator's task the same size as the policy's
        noise shrinks, so that a shift of one standard deviation looks alike early and late in training
        (docs/defaults.md, "Action scale"). A tanh-squashed policy's actions are divided by its pre-squash std: still
        a bijection, but not a standardisation. Other action spaces ignore it
    :param divergence_estimator: How the visitation divergence is estimated: ``"joint"`` (default, the paper's: one
        discriminator ``g(s, a)``, the policy's gradient through the actions drawn for it), ``"chain"``: the chain
        rule of the KL, a state-only discriminator ``g(s)`` for the state shift (its next-state term weighted by the
        stored action's probability ratio) plus the policy's own KL per state in closed form, or ``"auto"``:
        ``"chain"`` where it applies (``divergence="kl"`` and ``disc_action_scale="none"``), else ``"joint"``.
        ``"chain"`` needs ``divergence="kl"``; it logs the two parts as ``train/divergence_state`` and
        ``train/policy_kl`` (docs/algorithm.md, "The chain rule"; docs/defaults.md, "The chain rule at 1M"). The
        model's ``divergence_estimator`` holds the resolved value
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    rollout_buffer: DiceRolloutBuffer | DiceDictRolloutBuffer  # type: ignore[assignment]
    discriminator: Discriminator
    disc_optimizer: th.optim.Adam

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 2048,
        batch_size: int = 64,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        target_kl: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        divergence: str = "kl",
        dice_lambda: float | str = "target",
        lambda_quantile: float = 0.9,
        n_disc_steps: int = 1,
        disc_lr_factor: float | str = "auto",
        disc_lr_schedule: str = "follow",
        disc_net_arch: list[int] | None = None,
        disc_activation_fn: type[nn.Module] = nn.ReLU,
        disc_ortho_coef: float = 1e-4,
        disc_max_grad_norm: float = 0.5,
        disc_weight_decay: float = 0.0,
        initial_states: str = "rollout",
        disc_features_extractor_class: type[nn.Module] | None = None,
        disc_features_extractor_kwargs: dict[str, Any] | None = None,
        initial_states_capacity: int = 10_000,
        target_divergence: float = 0.1,
        disc_recycle_threshold: float | None = 0.025,
        disc_input: str = "auto",
        disc_gamma: float | None = None,
        disc_fan_in_reference: int | None = DISC_FAN_IN_REFERENCE,
        disc_action_scale: str = "none",
        divergence_estimator: str = "joint",
        disc_output_penalty: float = 0.0,
        _init_setup_model: bool = True,
    ):
        # PPODICE: our checks come first and raise ValueError (SB3's are asserts, gone under python -O).
        check_dice_params(
            divergence=divergence,
            dice_lambda=dice_lambda,
            lambda_quantile=lambda_quantile,
            n_disc_steps=n_disc_steps,
            disc_lr_factor=disc_lr_factor,
            disc_lr_schedule=disc_lr_schedule,
            disc_net_arch=disc_net_arch,
            disc_activation_fn=disc_activation_fn,
            disc_ortho_coef=disc_ortho_coef,
            disc_max_grad_norm=disc_max_grad_norm,
            disc_weight_decay=disc_weight_decay,
            initial_states=initial_states,
            disc_features_extractor_class=disc_features_extractor_class,
            disc_features_extractor_kwargs=disc_features_extractor_kwargs,
            initial_states_capacity=initial_states_capacity,
            target_divergence=target_divergence,
            disc_recycle_threshold=disc_recycle_threshold,
            disc_input=disc_input,
            gamma=gamma,
            disc_gamma=disc_gamma,
            disc_fan_in_reference=disc_fan_in_reference,
            disc_action_scale=disc_action_scale,
            divergence_estimator=divergence_estimator,
            disc_output_penalty=disc_output_penalty,
        )
        # PPO's numbers that SB3 lets through (or only asserts) but the updates cannot use
        for name, value in (
            ("learning_rate", learning_rate),
            ("n_steps", n_steps),
            ("batch_size", batch_size),
            ("n_epochs", n_epochs),
            ("gae_lambda", gae_lambda),
            ("clip_range", clip_range),
            ("clip_range_vf", clip_range_vf),
            ("vf_coef", vf_coef),
            ("max_grad_norm", max_grad_norm),
            ("target_kl", target_kl),
        ):
            check_range(name, value, ppo_family=True)
        if isinstance(env, str):
            # Build the env here (as SB3 would) so that its spaces are checked before any other work.
            env = maybe_make_env(env, verbose)
        check_spaces(env, rollout_buffer_class)

        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            normalize_advantage=normalize_advantage,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            target_kl=target_kl,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.divergence = divergence
        self.dice_lambda = float(dice_lambda) if not isinstance(dice_lambda, str) else dice_lambda
        self.lambda_quantile = float(lambda_quantile)
        self.n_disc_steps = int(n_disc_steps)
        self.disc_lr_factor = disc_lr_factor if isinstance(disc_lr_factor, str) else float(disc_lr_factor)
        self.disc_lr_schedule = disc_lr_schedule
        self.disc_net_arch = list(disc_net_arch) if disc_net_arch is not None else [64, 64]
        self.disc_activation_fn = disc_activation_fn
        self.disc_ortho_coef = float(disc_ortho_coef)
        self.disc_max_grad_norm = float(disc_max_grad_norm)
        self.disc_weight_decay = float(disc_weight_decay)
        self.disc_output_penalty = float(disc_output_penalty)
        self.initial_states = initial_states
        self.disc_features_extractor_class = disc_features_extractor_class
        self.disc_features_extractor_kwargs = disc_features_extractor_kwargs
        self.initial_states_capacity = initial_states_capacity
        self.target_divergence = float(target_divergence)
        self.disc_recycle_threshold = None if disc_recycle_threshold is None else float(disc_recycle_threshold)
        self.disc_input = disc_input
        self.disc_gamma = None if disc_gamma is None else float(disc_gamma)
        # disc_input="policy_features": running statistics of the features the discriminator reads (saved)
        self.disc_feature_rms: RunningMeanStd | None = None
        # dice_lambda="target": the lambda of the next update (saved with the model)
        self.target_lambda = TARGET_LAMBDA_INIT
        # disc_lr_factor="auto": the fan-in beyond which c shrinks (saved; None in zips saved before the rule)
        self.disc_fan_in_reference = None if disc_fan_in_reference is None else int(disc_fan_in_reference)
        self.disc_action_scale = disc_action_scale
        # disc_action_scale="policy_std": this update's per-dimension divisor of the actions (not saved: set per update)
        self._disc_action_std: th.Tensor | None = None
        self.divergence_estimator = divergence_estimator  # "auto" is resolved by _setup_model
        # divergence_estimator="chain": the two parts of the last update's divergence, for the logs (not saved)
        self._last_state_divergence = float("nan")
        self._last_policy_kl = float("nan")

        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------------------------------------
    # Setup, save / load
    # ------------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        # PPODICE: our buffers know next states; the FIFO capacity goes through rollout_buffer_kwargs.
        if self.rollout_buffer_class is None:
            is_dict = isinstance(self.observation_space, spaces.Dict)
            self.rollout_buffer_class = DiceDictRolloutBuffer if is_dict else DiceRolloutBuffer
        self.rollout_buffer_kwargs = {"initial_states_capacity": self.initial_states_capacity, **self.rollout_buffer_kwargs}
        super()._setup_model()
        self.divergence_estimator = resolve_divergence_estimator(
            self.divergence_estimator, self.divergence, self.disc_action_scale
        )
        self.disc_input = resolve_disc_input(
            self.disc_input, self.observation_space, self.disc_features_extractor_class, self.disc_features_extractor_kwargs
        )
        if self.disc_input == "policy_features" and self.disc_feature_rms is None:  # a loaded model keeps its own
            self.disc_feature_rms = RunningMeanStd(shape=(int(self.policy.pi_features_extractor.features_dim),))

        self._setup_regularizer()

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        return [*state_dicts, "discriminator", "disc_optimizer"], tensors

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "discriminator",
            "disc_optimizer",
            "disc_trainer",
            "_dice_generator",
            "_health_generator",
            "_recycle_generator",
            "_dice_np_rng",
            "_disc_action_std",
            "_last_state_divergence",
            "_last_policy_kl",
        ]

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfPPODICE],
        path: Any,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfPPODICE:
        """
        Load a PPODICE model (see :meth:`stable_baselines3.common.base_class.BaseAlgorithm.load`).

        A zip saved by plain PPO has no discriminator: it is refused with a pointer to :meth:`from_ppo`
        instead of being half-loaded with a fresh discriminator. A zip saved by version 0.1 (it has no
        ``disc_recycle_threshold``) trains on as it did: no recycling, and its ``disc_lr_factor="auto"`` is today's
        ``"per_sample"``. A zip without ``disc_input`` (saved before ``"auto"`` existed) keeps the discriminator it
        was saved with, ``"observation"``; one with ``"policy_features"`` but no ``disc_feature_rms`` goes on reading
        the features unstandardised, as it was trained. A zip without ``divergence_estimator`` (saved before the
        chain rule existed) keeps the joint estimate; ``divergence_estimator="auto"`` passed to ``load`` (as rl-zoo3
        passes an entry's keys when it trains on) keeps the zip's estimate.
        """
        zip_file = saved_file(path) if isinstance(path, (str, Path)) else None  # file-like objects go straight to SB3
        if zip_file is not None:
            check_model_zip(zip_file)  # a damaged member is named
        data, _, _ = load_from_zip_file(path, device=device, custom_objects=custom_objects)
        data = check_ppodice_data(path, data)
        if kwargs.get("divergence_estimator") == "auto":  # as a zoo entry passes it: the estimate the zip was trained with
            kwargs = {key: value for key, value in kwargs.items() if key != "divergence_estimator"}
        kwargs = {**legacy_load_kwargs(data), **kwargs}  # applied before _setup_model builds the discriminator
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        restore_legacy_settings(model, data)
        return model

    @classmethod
    def from_ppo(cls, ppo: PPO | Any, env: GymEnv | None = None, **ppodice_kwargs: Any) -> "PPODICE":
        """
        Start PPODICE from a trained PPO model: same hyperparameters, policy weights and policy optimizer
        state, a fresh discriminator.

        :param ppo: A :class:`~stable_baselines3.PPO` instance or the path of a PPO zip
        :param env: The environment (default: the PPO model's)
        :param ppodice_kwargs: PPODICE's own parameters (and PPO overrides)
        :return: The new model
        """
        ppo = ppo if isinstance(ppo, PPO) else load_ppo(ppo, env)
        env = env if env is not None else ppo.get_env()
        model = cls(type(ppo.policy), env, **{**ppo_params(ppo), **ppodice_kwargs})  # type: ignore[arg-type]
        model.policy.load_state_dict(ppo.policy.state_dict())
        model.policy.optimizer.load_state_dict(ppo.policy.optimizer.state_dict())
        model.num_timesteps = ppo.num_timesteps
        return model

    # ------------------------------------------------------------------------------------------------
    # Rollouts: record true next states (the thinnest override that sees them)
    # ------------------------------------------------------------------------------------------------
    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)
        if dones is None:
            return
        # PPODICE: called by collect_rollouts just before rollout_buffer.add: a time-limit truncation's
        # true next state is the terminal observation (already normalised by VecNormalize).
        for idx, done in enumerate(dones):
            info = infos[idx]
            if done and info.get("TimeLimit.truncated", False) and info.get("terminal_observation") is not None:
                self.rollout_buffer.add_truncation(idx, info["terminal_observation"])

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        continue_training = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        # PPODICE: s' of the last row is the observation after the rollout.
        rollout_buffer.set_last_observation(self._last_obs)  # type: ignore[attr-defined]
        return continue_training

    def learn(
        self: SelfPPODICE,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "PPODICE",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPPODICE:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )


def __getattr__(name: str) -> Any:
    """Names that moved to another module of the algorithm still import, with a warning."""
    return moved_attribute(__name__, name)
