"""
PPODICE's settings: the allowed values of its parameters, the discriminator's step-budget rules and the checks that
refuse a bad value by name before any work starts (SB3's own checks are asserts). The design behind the defaults is
in ``docs/algorithm.md``, their measurements in ``docs/defaults.md``.
"""

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.type_aliases import GymEnv
from torch import nn

from sb3_ppodice.common.ranges import NON_NEGATIVE, POSITIVE, Range, check_number
from sb3_ppodice.ppodice.buffers import DiceDictRolloutBuffer, DiceRolloutBuffer
from sb3_ppodice.ppodice.divergences import DIVERGENCES

SUPPORTED_ACTION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)
LAMBDA_MODES = ("adaptive", "target")
#: ``dice_lambda="target"``: lambda of the first update, and the range it is kept in
TARGET_LAMBDA_INIT = 0.1
TARGET_LAMBDA_BOUNDS = (0.01, 100.0)
#: the health check warns once when the held-out estimate rests on fewer than this share of the rollout's
#: transitions (``train/divergence_ess``, :func:`~sb3_ppodice.ppodice.divergences.effective_share`)
ESS_WARNING = 0.1
DISC_LR_SCHEDULES = ("follow", "constant")
INITIAL_STATES = ("rollout", "episode_starts")
DISC_LR_FACTOR_MODES = ("auto", "per_sample")
DISC_INPUTS = ("auto", "observation", "policy_features")
#: disc_action_scale: how the discriminator sees Box actions (``"policy_std"``: divided per dimension by the rollout
#: policy's standard deviation, fixed within an update; the estimand is unchanged, since the map is a bijection)
DISC_ACTION_SCALES = ("none", "policy_std")
#: divergence_estimator: ``"joint"`` (the paper's: one discriminator g(s, a) for the state-action divergence),
#: ``"chain"`` (the chain rule of the KL: a state-only discriminator for the state shift plus the policy's own KL per
#: state in closed form; ``docs/algorithm.md``) or ``"auto"`` (``"chain"`` wherever it applies,
#: :func:`resolve_divergence_estimator`); the default is ``"joint"``
DIVERGENCE_ESTIMATORS = ("auto", "joint", "chain")
#: ``disc_lr_factor="auto"``: the discriminator's movement budget per update. Adam moves each weight by about its
#: learning rate at every step, whatever the gradient's scale or the batch size, so what one update moves the
#: discriminator is about ``c * lr(1) * (its steps per update)``, the steps being ``n_epochs * n_minibatches * K``.
#: 0.15 is that product on the zoo's CartPole at c = 1.5 (20 epochs x 1 minibatch x K = 5 at lr 1e-3), the setting
#: where the discriminator was measured to stay alive and generalise; on the paper's MuJoCo recipe (10 x 32 x K)
#: it gives c = 1.5625 / K (docs/defaults.md has the rule and its measurements).
DISC_STEP_BUDGET = 0.15
#: ``disc_lr_factor="per_sample"`` (the rule of version 0.1, then called "auto"): the budget ``c * lr(1) * n_epochs *
#: K`` per rollout sample, which ignores the minibatch count; 0.15 gives the paper's c = 10 on its MuJoCo recipe.
PER_SAMPLE_DISC_LR_BUDGET = 0.15


#: ``disc_lr_factor="auto"`` on wide layers: the widest fan-in the budget was measured at (the ``[64, 64]``
#: discriminators of CartPole, MuJoCo and the probes, whose inputs are 4 to 23 wide, so that their widest layers read
#: 64 inputs). Adam moves every incoming weight of a unit by about its learning rate, and the moves share the sign of
#: the inputs they multiply (a weight's gradient is the unit's output gradient times its input), so the unit's
#: pre-activation moves about ``fan_in`` times as far as one weight: the maximal-update rule for Adam (learning rate
#: proportional to 1 / fan_in). A discriminator whose widest MLP layer reads more inputs gets c scaled by
#: ``DISC_FAN_IN_REFERENCE / fan_in`` (docs/defaults.md, "Image observations").
DISC_FAN_IN_REFERENCE = 64


def fan_in_scale(fan_in: int, reference: int | None = DISC_FAN_IN_REFERENCE) -> float:
    """
    :param fan_in: The widest fan-in of the discriminator's MLP layers
    :param reference: :data:`DISC_FAN_IN_REFERENCE`, or None for no scaling (zips saved before the rule)
    :return: ``min(1, reference / fan_in)``: 1 up to the reference width, smaller beyond it
    """
    if reference is None:
        return 1.0
    if not isinstance(fan_in, int) or fan_in < 1:
        raise ValueError(f"fan_in={fan_in!r} must be a positive integer (the widest linear layer's inputs)")
    return min(1.0, reference / fan_in)


def auto_disc_lr_factor(
    initial_learning_rate: float, n_epochs: int, n_disc_steps: int, n_minibatches: int, fan_in: int | None = None
) -> float:
    """
    ``disc_lr_factor="auto"``: the c for which the discriminator's Adam steps of one update move it by
    :data:`DISC_STEP_BUDGET` (``c * lr(1) * n_epochs * n_minibatches * n_disc_steps``), scaled by
    :func:`fan_in_scale` when its widest MLP layer reads more than :data:`DISC_FAN_IN_REFERENCE` inputs.

    :param initial_learning_rate: The policy's learning rate at the start of training
    :param n_epochs: PPO epochs per update
    :param n_disc_steps: K
    :param n_minibatches: Minibatches per epoch (``ceil(n_steps * n_envs / batch_size)``)
    :param fan_in: The widest fan-in of the discriminator's MLP layers (None: no scaling)
    :return: c
    """
    if not initial_learning_rate > 0 or not np.isfinite(initial_learning_rate):
        raise ValueError(f"disc_lr_factor='auto' needs a positive finite initial learning rate, got {initial_learning_rate!r}")
    scale = 1.0 if fan_in is None else fan_in_scale(fan_in)
    return scale * DISC_STEP_BUDGET / (initial_learning_rate * n_epochs * n_minibatches * n_disc_steps)


def per_sample_disc_lr_factor(initial_learning_rate: float, n_epochs: int, n_disc_steps: int) -> float:
    """
    ``disc_lr_factor="per_sample"`` (version 0.1's "auto"): the c that gives each rollout sample the budget
    :data:`PER_SAMPLE_DISC_LR_BUDGET` per update (``c * lr(1) * n_epochs * n_disc_steps``); 10 on the paper's MuJoCo
    recipe. It ignores the number of minibatches, so it lets a 32-minibatch recipe move 32x more than a 1-minibatch one.

    :param initial_learning_rate: The policy's learning rate at the start of training
    :param n_epochs: PPO epochs per update
    :param n_disc_steps: K
    :return: c
    """
    if not initial_learning_rate > 0 or not np.isfinite(initial_learning_rate):
        raise ValueError(
            f"disc_lr_factor='per_sample' needs a positive finite initial learning rate, got {initial_learning_rate!r}"
        )
    return PER_SAMPLE_DISC_LR_BUDGET / (initial_learning_rate * n_epochs * n_disc_steps)


def _check_lambda_target_and_recycling(target_divergence: float, disc_recycle_threshold: float | None) -> None:
    """Raise ``ValueError`` for a bad ``target_divergence`` or ``disc_recycle_threshold``."""
    check_number("target_divergence", target_divergence, POSITIVE)
    if disc_recycle_threshold is not None:
        check_number("disc_recycle_threshold", disc_recycle_threshold, NON_NEGATIVE)
        if not disc_recycle_threshold < 1:
            raise ValueError(
                f"disc_recycle_threshold={disc_recycle_threshold!r} must be in [0, 1) (a unit's score relative to its "
                "layer's mean; 1 would recycle average units) or None (no recycling)"
            )


def _check_module_class(name: str, value: Any) -> None:
    """Raise ``ValueError`` unless ``value`` is a ``torch.nn.Module`` subclass (not an instance, not a name)."""
    if not (isinstance(value, type) and issubclass(value, nn.Module)):
        hint = (
            " (a dotted name such as 'torch.nn.ReLU' is resolved by the YAML configs, not here)"
            if isinstance(value, str)
            else ""
        )
        raise ValueError(f"{name}={value!r} must be a torch.nn.Module subclass such as torch.nn.ReLU{hint}")


def resolve_disc_input(
    disc_input: str,
    observation_space: spaces.Space,
    disc_features_extractor_class: Any,
    disc_features_extractor_kwargs: Any = None,
) -> str:
    """
    ``disc_input="auto"``: ``"policy_features"`` where the observations hold an image (a Box image, or a Dict with
    one), so that the discriminator is an MLP on the policy's features instead of a second CNN; ``"observation"``
    elsewhere, and wherever the discriminator is given a features extractor (class or keyword arguments) of its own
    (docs/defaults.md, "Image observations").

    :return: ``"observation"`` or ``"policy_features"``
    """
    if disc_input != "auto":
        return disc_input
    subspaces = observation_space.spaces.values() if isinstance(observation_space, spaces.Dict) else [observation_space]
    has_image = any(is_image_space(space, check_channels=False) for space in subspaces)
    return auto_disc_input(has_image, disc_features_extractor_class, disc_features_extractor_kwargs)


def resolve_divergence_estimator(divergence_estimator: str, divergence: str, disc_action_scale: str) -> str:
    """
    ``divergence_estimator="auto"``: ``"chain"`` where the chain rule applies (``divergence="kl"`` and a
    discriminator that reads no actions, ``disc_action_scale="none"``), ``"joint"`` elsewhere (the other divergences
    have no chain rule; docs/defaults.md, "The chain rule at 1M").

    :return: ``"joint"`` or ``"chain"``
    """
    if divergence_estimator != "auto":
        return divergence_estimator
    return "chain" if divergence == "kl" and disc_action_scale == "none" else "joint"


def auto_disc_input(has_image: bool, disc_features_extractor_class: Any, disc_features_extractor_kwargs: Any) -> str:
    """``disc_input="auto"``'s rule (:func:`resolve_disc_input`) once it is known whether the observations hold an image."""
    own_extractor = disc_features_extractor_class is not None or disc_features_extractor_kwargs is not None
    return "policy_features" if has_image and not own_extractor else "observation"


def _check_gamma(gamma: Any, disc_gamma: Any) -> None:
    """
    The visitation distributions weight the initial states by ``1 - disc_gamma`` (``disc_gamma`` None: ``gamma``):
    refuse what SB3 lets through but the estimator cannot use. With a ``disc_gamma`` of its own, PPO's ``gamma``
    may be 1 (undiscounted returns, as in episodic studies).
    """
    if disc_gamma is None:
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0 <= gamma < 1:
            raise ValueError(
                f"gamma={gamma!r} must be a float in [0, 1): PPO-DICE's divergence weights the initial states by 1 - gamma"
                " (set disc_gamma in [0, 1) to train PPO with gamma = 1)"
            )
        return
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0 <= gamma <= 1:
        raise ValueError(f"gamma={gamma!r} must be a float in [0, 1]")
    if isinstance(disc_gamma, bool) or not isinstance(disc_gamma, (int, float)) or not 0 <= disc_gamma < 1:
        raise ValueError(
            f"disc_gamma={disc_gamma!r} must be a float in [0, 1) or None (the policy's gamma): the divergence weights "
            "the initial states by 1 - disc_gamma"
        )


def check_spaces(env: GymEnv | None, rollout_buffer_class: type[RolloutBuffer] | None) -> None:
    """Raise ``ValueError`` for an action space PPODICE cannot regularise, or a buffer without next observations."""
    if env is None:
        return
    action_space, observation_space = env.action_space, env.observation_space
    if not isinstance(action_space, SUPPORTED_ACTION_SPACES):
        allowed = ", ".join(s.__name__ for s in SUPPORTED_ACTION_SPACES)
        raise ValueError(f"PPODICE does not support the action space {action_space}: use one of {allowed}")
    if rollout_buffer_class is not None:
        expected = DiceDictRolloutBuffer if isinstance(observation_space, spaces.Dict) else DiceRolloutBuffer
        if not (isinstance(rollout_buffer_class, type) and issubclass(rollout_buffer_class, expected)):
            raise ValueError(
                f"rollout_buffer_class={rollout_buffer_class!r} is not supported: PPODICE needs next observations, "
                f"use {expected.__module__}.{expected.__name__} or a subclass of it (or None)"
            )


def _check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    """Raise ``ValueError`` unless ``value`` is one of the strings ``allowed``."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name}={value!r} is not supported: use one of {allowed}")


def _check_dice_lambda(dice_lambda: Any) -> None:
    if isinstance(dice_lambda, str):
        if dice_lambda not in LAMBDA_MODES:
            raise ValueError(f"dice_lambda={dice_lambda!r} is not supported: use one of {LAMBDA_MODES} or a float >= 0")
    elif isinstance(dice_lambda, bool) or not isinstance(dice_lambda, (int, float)) or not np.isfinite(dice_lambda):
        raise ValueError(f"dice_lambda={dice_lambda!r} is not supported: use one of {LAMBDA_MODES} or a finite float >= 0")
    elif dice_lambda < 0:
        raise ValueError(f"dice_lambda={dice_lambda!r} must be >= 0 (or one of {LAMBDA_MODES})")


def _check_disc_lr_factor(disc_lr_factor: Any) -> None:
    if isinstance(disc_lr_factor, str):
        if disc_lr_factor not in DISC_LR_FACTOR_MODES:
            raise ValueError(
                f"disc_lr_factor={disc_lr_factor!r} is not supported: use one of {DISC_LR_FACTOR_MODES} or a finite float > 0"
            )
    elif (
        isinstance(disc_lr_factor, bool)
        or not isinstance(disc_lr_factor, (int, float))
        or not disc_lr_factor > 0
        or not np.isfinite(disc_lr_factor)
    ):
        raise ValueError(f"disc_lr_factor={disc_lr_factor!r} must be one of {DISC_LR_FACTOR_MODES} or a finite float > 0")


def check_dice_params(
    *,
    divergence: str,
    dice_lambda: float | str,
    lambda_quantile: float,
    n_disc_steps: int,
    disc_lr_factor: float | str,
    disc_lr_schedule: str,
    disc_net_arch: list[int] | None,
    disc_activation_fn: Any,
    disc_ortho_coef: float,
    disc_max_grad_norm: float,
    disc_weight_decay: float,
    initial_states: str,
    disc_features_extractor_class: Any,
    disc_features_extractor_kwargs: Any,
    initial_states_capacity: int,
    target_divergence: float,
    disc_recycle_threshold: float | None,
    gamma: Any,
    disc_input: str = "auto",
    disc_gamma: Any = None,
    disc_fan_in_reference: Any = DISC_FAN_IN_REFERENCE,
    disc_action_scale: str = "none",
    divergence_estimator: str = "joint",
    disc_output_penalty: Any = 0.0,
) -> None:
    """
    Every check of the parameters PPODICE adds to PPO's, and of ``gamma``: a ``ValueError`` that names the parameter,
    its value and what is allowed, before any work starts.
    """
    _check_choice("divergence", divergence, DIVERGENCES)
    _check_dice_lambda(dice_lambda)
    _check_lambda_target_and_recycling(target_divergence, disc_recycle_threshold)
    check_number("lambda_quantile", lambda_quantile, Range(0.0, 1.0, low_open=True))
    check_number("n_disc_steps", n_disc_steps, Range(1, integer=True), note="K discriminator steps per policy step")
    _check_disc_lr_factor(disc_lr_factor)
    _check_choice("disc_lr_schedule", disc_lr_schedule, DISC_LR_SCHEDULES)
    if disc_net_arch is not None and (
        not isinstance(disc_net_arch, (list, tuple))
        or not all(isinstance(w, int) and not isinstance(w, bool) and w > 0 for w in disc_net_arch)
    ):
        raise ValueError(
            f"disc_net_arch={disc_net_arch!r} must be a list of positive integers (hidden layer widths; [] is a linear "
            "discriminator, which has no units to count or recycle)"
        )
    check_number("disc_ortho_coef", disc_ortho_coef, NON_NEGATIVE)
    check_number("disc_max_grad_norm", disc_max_grad_norm, POSITIVE)
    check_number("disc_weight_decay", disc_weight_decay, NON_NEGATIVE)
    check_number("disc_output_penalty", disc_output_penalty, NON_NEGATIVE)
    _check_choice("initial_states", initial_states, INITIAL_STATES)
    check_number("initial_states_capacity", initial_states_capacity, Range(1, integer=True))
    _check_module_class("disc_activation_fn", disc_activation_fn)
    if disc_features_extractor_class is not None:
        _check_module_class("disc_features_extractor_class", disc_features_extractor_class)
    if disc_features_extractor_kwargs is not None and not isinstance(disc_features_extractor_kwargs, dict):
        raise ValueError(
            f"disc_features_extractor_kwargs={disc_features_extractor_kwargs!r} must be a dict of keyword arguments or None"
        )
    _check_gamma(gamma, disc_gamma)
    if disc_fan_in_reference is not None:
        check_number("disc_fan_in_reference", disc_fan_in_reference, Range(1, integer=True), note="None turns the rule off")
    _check_choice("disc_input", disc_input, DISC_INPUTS)
    _check_choice("disc_action_scale", disc_action_scale, DISC_ACTION_SCALES)
    _check_choice("divergence_estimator", divergence_estimator, DIVERGENCE_ESTIMATORS)
    if divergence_estimator == "chain":
        if divergence != "kl":
            raise ValueError(
                f"divergence_estimator='chain' needs divergence='kl', got divergence={divergence!r}: the chain rule "
                "that splits the visitation divergence into a state part and the policy's own KL holds for the KL only"
            )
        if disc_action_scale != "none":
            raise ValueError(
                f"disc_action_scale={disc_action_scale!r} is for divergence_estimator='joint': with 'chain' the "
                "discriminator reads no actions (use disc_action_scale='none')"
            )
    if disc_input == "policy_features":  # with "auto" they make it read observations
        for name, value in (
            ("disc_features_extractor_class", disc_features_extractor_class),
            ("disc_features_extractor_kwargs", disc_features_extractor_kwargs),
        ):
            if value is not None:
                raise ValueError(
                    f"{name}={value!r} is for disc_input='observation' (or 'auto'): with 'policy_features' the "
                    "discriminator reads the policy's features"
                )
