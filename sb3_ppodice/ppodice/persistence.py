"""
What :meth:`PPODICE.load <sb3_ppodice.ppodice.ppodice.PPODICE.load>` and :meth:`~sb3_ppodice.ppodice.ppodice.PPODICE.from_ppo`
need besides SB3: telling a PPODICE zip from a PPO one, the rules that let zips of earlier versions train on as they
were saved, and the PPO hyperparameters that carry over.
"""

from typing import Any

from stable_baselines3 import PPO
from stable_baselines3.common.type_aliases import GymEnv

from sb3_ppodice.common.model_zip import check_model_zip, saved_file

#: Saved hyperparameters that mark a PPODICE zip (a PPO zip has none of them)
DICE_ATTRIBUTES = ("divergence", "dice_lambda", "n_disc_steps", "disc_lr_factor")

#: The hyperparameters :meth:`~sb3_ppodice.ppodice.ppodice.PPODICE.from_ppo` takes over from the PPO model
PPO_PARAMETERS = (
    "n_steps",
    "batch_size",
    "n_epochs",
    "gamma",
    "gae_lambda",
    "clip_range",
    "clip_range_vf",
    "normalize_advantage",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "use_sde",
    "sde_sample_freq",
    "target_kl",
    "policy_kwargs",
    "verbose",
    "seed",
)


def check_ppodice_data(path: Any, data: dict[str, Any] | None) -> dict[str, Any]:
    """
    Refuse a zip saved by plain PPO (it has no discriminator), with a pointer to ``from_ppo``, instead of half-loading
    it with a fresh discriminator.

    :param path: What the caller passed to ``load`` (for the message)
    :param data: The zip's saved attributes
    :return: ``data``
    :raises ValueError: When one of :data:`DICE_ATTRIBUTES` is missing
    """
    missing = [name for name in DICE_ATTRIBUTES if data is None or name not in data]
    if missing:
        raise ValueError(
            f"{path!r} is not a PPODICE model (it has no {', '.join(missing)}): it was probably saved by PPO. "
            "Use PPODICE.from_ppo(path, env, **ppodice_kwargs) to start PPODICE from its policy, "
            "with a fresh discriminator."
        )
    assert data is not None
    return data


def legacy_load_kwargs(data: dict[str, Any]) -> dict[str, Any]:
    """
    The settings a zip of an earlier version needs before the discriminator is built: one without ``disc_input``
    (saved before ``"auto"`` existed) keeps the discriminator it was saved with, ``"observation"``; one without
    ``divergence_estimator`` (saved before the chain rule existed) keeps the joint estimate it was trained with.

    :param data: The zip's saved attributes
    :return: Keyword arguments for SB3's ``load`` (the caller's own take precedence)
    """
    kwargs: dict[str, Any] = {}
    if "disc_input" not in data:
        kwargs["disc_input"] = "observation"
    if "divergence_estimator" not in data:
        kwargs["divergence_estimator"] = "joint"
    return kwargs


def restore_legacy_settings(model: Any, data: dict[str, Any]) -> None:
    """
    After loading, the rules that let a zip of an earlier version train on as it did.

    * Saved with ``"policy_features"`` but without ``disc_feature_rms``: the features stay unstandardised, as the
      discriminator was trained on them.
    * Saved by version 0.1 (no ``disc_recycle_threshold``): no recycling, and its ``disc_lr_factor="auto"`` is
      today's ``"per_sample"``.
    * Saved before the fan-in rule of ``disc_lr_factor="auto"`` (no ``disc_fan_in_reference``): c is not scaled
      by the discriminator's widest fan-in, as it was trained.

    :param model: The loaded PPODICE model
    :param data: The zip's saved attributes
    """
    if "disc_feature_rms" not in data:
        model.disc_feature_rms = None
    if "disc_fan_in_reference" not in data:
        model.disc_fan_in_reference = None
    if "disc_recycle_threshold" not in data:
        model.disc_recycle_threshold = None
        if model.disc_lr_factor == "auto":
            model.disc_lr_factor = "per_sample"


def load_ppo(path: Any, env: GymEnv | None) -> PPO:
    """
    A PPO model from the path of its zip, a damaged member named.

    :param path: The zip's path (SB3's resolution: the path, else the path + ``".zip"``)
    :param env: The environment to attach, if any
    :return: The PPO model
    :raises ValueError: When there is no such file
    """
    zip_file = saved_file(path)
    if zip_file is None:
        raise ValueError(f"ppo={str(path)!r} is neither a PPO model nor the path of a saved one (no such file)")
    check_model_zip(zip_file)
    return PPO.load(path, env=env)


def ppo_params(ppo: PPO) -> dict[str, Any]:
    """
    :param ppo: A PPO model
    :return: Its hyperparameters, as keyword arguments of ``PPODICE`` (:data:`PPO_PARAMETERS`, the learning rate and
        the device)
    """
    params: dict[str, Any] = {name: getattr(ppo, name) for name in PPO_PARAMETERS}
    params["learning_rate"] = ppo.learning_rate
    params["device"] = ppo.device
    return params
