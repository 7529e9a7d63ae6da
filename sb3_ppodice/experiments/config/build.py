"""Building from a validated entry: classes and schedules resolved, the envs, the noise, the callbacks and the model."""

import copy
import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecEnvWrapper,
    VecFrameStack,
    VecNormalize,
    VecTransposeImage,
)

from sb3_ppodice.experiments.config.checks import (
    ZOO_KEYS,
    ZOO_SCHEDULE_KEYS,
    algorithm_keys,
    class_bounds,
    is_schedule,
    policy_kwarg_keys,
    resolve_class,
    resolve_policy_class,
    validate_entry,
)
from sb3_ppodice.experiments.config.files import REQUIRED_KEYS, hyperparams_path, is_atari, read_hyperparams_file, select_entry
from sb3_ppodice.experiments.config.registry import get_algorithm_class, resolve_dotted_name
from sb3_ppodice.experiments.config.schedules import LIN_RE, LinearSchedule


def resolve_hyperparams(
    algo: str | type,
    hyperparams: Mapping[str, Any],
    *,
    for_zoo: bool = False,
    path: str | Path | None = None,
    env: str | None = None,
) -> dict[str, Any]:
    """
    Turn a validated entry into Python objects: dotted class names into classes (top level and in
    ``policy_kwargs``), ``lin_<value>`` into :class:`LinearSchedule`, ``train_freq`` lists into tuples.

    :param algo: Algorithm name, dotted class name or class
    :param hyperparams: A validated entry (see :func:`load_hyperparams`)
    :param for_zoo: Leave what rl-zoo3 resolves itself as it is (the ``lin_`` strings of
        :data:`ZOO_SCHEDULE_KEYS`, wrapper and callback names, ``policy``), so that the zoo sees the same
        values it would read from the file
    :param path: The file, for error messages
    :param env: The entry's name, for error messages
    :return: A new dict
    """
    where: dict[str, Any] = {"path": path, "env": env}
    allowed = algorithm_keys(algo)
    resolved = copy.deepcopy(dict(hyperparams))
    for key, value in resolved.items():
        annotation = allowed.get(key, Any)
        if is_schedule(annotation) and isinstance(value, str) and not (for_zoo and key in ZOO_SCHEDULE_KEYS):
            match = LIN_RE.match(value)
            assert match is not None, "validate_entry checks schedule strings"
            resolved[key] = LinearSchedule(float(match["value"]))
            continue
        bounds = class_bounds(annotation)
        if bounds and isinstance(value, str):
            resolved[key] = resolve_class(key, value, bounds, where)
    if "policy_kwargs" in resolved:
        policy_class = resolve_policy_class(algo, resolved.get("policy", "MlpPolicy"), where)
        policy_keys = policy_kwarg_keys(policy_class)
        policy_kwargs = resolved["policy_kwargs"]
        for sub_key, sub_value in policy_kwargs.items():
            bounds = class_bounds(policy_keys.get(sub_key, Any))
            if bounds and isinstance(sub_value, str):
                policy_kwargs[sub_key] = resolve_class(f"policy_kwargs.{sub_key}", sub_value, bounds, where)
    if isinstance(resolved.get("train_freq"), list):
        resolved["train_freq"] = tuple(resolved["train_freq"])
    if not for_zoo and isinstance(resolved.get("policy"), str) and "." in resolved["policy"]:
        resolved["policy"] = resolve_policy_class(algo, resolved["policy"], where)
    return resolved


@dataclass
class ZooSettings:
    """What rl-zoo3 consumes itself from an entry: the environment's construction and the training length."""

    n_timesteps: int
    n_envs: int = 1
    normalize: bool = False
    normalize_kwargs: dict[str, Any] = field(default_factory=dict)
    env_wrapper: Any = None
    vec_env_wrapper: Any = None
    callback: Any = None
    frame_stack: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    monitor_kwargs: dict[str, Any] = field(default_factory=dict)
    noise_type: str | None = None
    noise_std: float | None = None


def split_hyperparams(hyperparams: Mapping[str, Any]) -> tuple[dict[str, Any], ZooSettings]:
    """
    Separate the constructor's keyword arguments from the keys the zoo consumes, as rl-zoo3 does
    (``normalize`` uses the entry's ``gamma``, like the zoo).

    :param hyperparams: A resolved entry (see :func:`resolve_hyperparams`)
    :return: ``(constructor kwargs, zoo settings)``
    """
    kwargs = dict(hyperparams)
    consumed = {key: kwargs.pop(key) for key in list(kwargs) if key in ZOO_KEYS and key not in ("policy", "policy_kwargs")}
    normalize = consumed.pop("normalize", False)
    normalize_kwargs = dict(normalize) if isinstance(normalize, dict) else {}
    if normalize and "gamma" in kwargs:
        normalize_kwargs["gamma"] = kwargs["gamma"]
    settings = ZooSettings(
        n_timesteps=int(consumed.pop("n_timesteps")),
        normalize=bool(normalize),
        normalize_kwargs=normalize_kwargs,
        **consumed,
    )
    return kwargs, settings


def _wrapper_callable(spec: Any) -> Callable[[Any], Any] | None:
    """Chain the wrappers of an ``env_wrapper`` / ``vec_env_wrapper`` value (name, {name: kwargs} or a list)."""
    if spec is None:
        return None
    chain = []
    for item in spec if isinstance(spec, list) else [spec]:
        name, kwargs = next(iter(item.items())) if isinstance(item, dict) else (item, None)
        chain.append((resolve_dotted_name(name) if isinstance(name, str) else name, kwargs or {}))

    def wrap(env: Any) -> Any:
        for wrapper_class, kwargs in chain:
            env = wrapper_class(env, **kwargs)
        return env

    return wrap


def make_vec_env_from_hyperparams(
    env_id: str,
    settings: ZooSettings,
    *,
    n_envs: int | None = None,
    seed: int | None = None,
    eval_env: bool = False,
    monitor_dir: str | None = None,
    vec_env_cls: type[DummyVecEnv] | type[SubprocVecEnv] = DummyVecEnv,
) -> VecEnv:
    """
    Build the vectorised env as rl-zoo3 does: wrappers, ``Monitor``, ``VecNormalize``, frame stacking.

    :param env_id: Gymnasium env id
    :param settings: From :func:`split_hyperparams`
    :param n_envs: Number of envs (default: the entry's ``n_envs``)
    :param seed: Seed of the first env
    :param eval_env: Do not normalise rewards nor update normalisation statistics
    :param monitor_dir: Where ``Monitor`` writes its files
    :param vec_env_cls: ``DummyVecEnv`` or ``SubprocVecEnv``
    """
    is_atari(env_id)  # registers the Atari ids if ale_py is installed
    env = make_vec_env(
        env_id,
        n_envs=settings.n_envs if n_envs is None else n_envs,
        seed=seed,
        env_kwargs=settings.env_kwargs,
        monitor_dir=monitor_dir,
        wrapper_class=_wrapper_callable(settings.env_wrapper),
        vec_env_cls=vec_env_cls,
        monitor_kwargs=settings.monitor_kwargs,
    )
    vec_wrapper = _wrapper_callable(settings.vec_env_wrapper)
    if vec_wrapper is not None:
        env = vec_wrapper(env)
    if settings.normalize:
        normalize_kwargs = dict(settings.normalize_kwargs)
        if eval_env:
            normalize_kwargs.update(norm_reward=False, training=False)
        env = VecNormalize(env, **normalize_kwargs)
    if settings.frame_stack is not None:
        env = VecFrameStack(env, settings.frame_stack)
    space = env.observation_space
    spaces = list(space.spaces.values()) if isinstance(space, gym.spaces.Dict) else [space]
    if any(isinstance(s, gym.spaces.Box) and is_image_space(s) and not is_image_space_channels_first(s) for s in spaces):
        # channels first (every image of a Dict), as rl-zoo3 does for both envs: SB3 would wrap the training env
        # itself, and the evaluation env would then be of another type (EvalCallback warns)
        env = VecTransposeImage(env)
    return env


class SpacesOnlyVecEnv(VecEnvWrapper):
    """
    ``num_envs`` copies of one built env, as far as a constructor can see: the spaces, the wrapper chain and the
    attributes of its one env. It cannot step. Plan-time checks use it, since building the entry's 8 Atari emulators
    to read two spaces costs seconds per run.

    :param venv: One env, built as the entry builds its envs
    :param num_envs: The entry's ``n_envs``
    """

    def __init__(self, venv: VecEnv, num_envs: int):
        self.venv = venv
        VecEnv.__init__(self, num_envs, venv.observation_space, venv.action_space)
        self.class_attributes = dict(inspect.getmembers(self.__class__))  # as VecEnvWrapper.__init__ sets it

    def _repeat(self, values: list[Any], indices: Any) -> list[Any]:
        count = self.num_envs if indices is None else len(list(self._get_indices(indices)))
        return [values[0]] * count

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return self._repeat(self.venv.get_attr(attr_name, [0]), indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        return self._repeat(self.venv.env_is_wrapped(wrapper_class, [0]), indices)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        raise RuntimeError("SpacesOnlyVecEnv is for constructor checks: it runs no env method")

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise RuntimeError("SpacesOnlyVecEnv is for constructor checks: it sets no env attribute")

    def reset(self) -> Any:
        raise RuntimeError("SpacesOnlyVecEnv is for constructor checks: it cannot reset")

    def step_async(self, actions: np.ndarray) -> None:
        raise RuntimeError("SpacesOnlyVecEnv is for constructor checks: it cannot step")

    def step_wait(self) -> Any:
        raise RuntimeError("SpacesOnlyVecEnv is for constructor checks: it cannot step")


def load_normalization(env: VecEnv, path: str | Path) -> tuple[VecEnv, VecNormalize]:
    """
    Put the ``VecNormalize`` saved at ``path`` in place of the one in ``env``'s wrapper chain, wherever it is:
    rl-zoo3 stacks frames and transposes images above it, so it is not always the outermost wrapper.

    :param env: A vectorised env built with ``normalize`` (see :func:`make_vec_env_from_hyperparams`)
    :param path: A ``vecnormalize.pkl`` written by ``VecNormalize.save``
    :return: ``(env, the loaded VecNormalize)``; ``env`` is the loaded one itself when it was outermost
    :raises ValueError: When ``env`` has no ``VecNormalize``, naming the file
    """
    above: VecEnvWrapper | None = None
    current: VecEnv = env
    while not isinstance(current, VecNormalize):
        if not isinstance(current, VecEnvWrapper):
            raise ValueError(
                f"{str(path)!r} holds VecNormalize statistics, but the env built for it has no VecNormalize "
                f"(its wrappers: {type(env).__name__} ... {type(current).__name__})"
            )
        above, current = current, current.venv
    loaded = VecNormalize.load(str(path), current.venv)
    if above is None:
        return loaded, loaded
    above.venv = loaded
    return env, loaded


def action_noise(settings: ZooSettings, env: VecEnv) -> ActionNoise | None:
    """
    :param settings: From :func:`split_hyperparams`
    :param env: The training env
    :return: The entry's exploration noise (``noise_type`` / ``noise_std``), or None
    """
    if settings.noise_type is None:
        return None
    assert isinstance(env.action_space, gym.spaces.Box), "action noise needs a Box action space"
    n_actions = env.action_space.shape[0]
    sigma = float(settings.noise_std or 0.0) * np.ones(n_actions)
    if settings.noise_type == "normal":
        return NormalActionNoise(mean=np.zeros(n_actions), sigma=sigma)
    return OrnsteinUhlenbeckActionNoise(mean=np.zeros(n_actions), sigma=sigma)


def make_callbacks(settings: ZooSettings) -> list[Any]:
    """
    Instantiate the entry's ``callback`` value as rl-zoo3 does (a dotted name, ``{name: kwargs}`` or a list).

    :param settings: From :func:`split_hyperparams`
    :return: The callbacks (empty without a ``callback`` key)
    """
    spec = settings.callback
    if spec is None:
        return []
    callbacks = []
    for item in spec if isinstance(spec, list) else [spec]:
        name, kwargs = next(iter(item.items())) if isinstance(item, dict) else (item, None)
        cls = resolve_dotted_name(name) if isinstance(name, str) else name
        callbacks.append(cls(**(kwargs or {})))
    return callbacks


def make_model(
    algo: str,
    env_id: str,
    path: str | Path | None = None,
    *,
    conf_set: str = "default",
    overrides: Mapping[str, Any] | None = None,
    n_envs: int | None = None,
    seed: int | None = None,
    verbose: int = 0,
    device: str = "auto",
    tensorboard_log: str | None = None,
) -> tuple[BaseAlgorithm, ZooSettings]:
    """
    Build a model from a hyperparameter file outside rl-zoo3, the way the zoo builds it.
    Precedence: code defaults < selected entry < ``overrides`` (e.g. a sweep point; validated too).

    :param algo: Algorithm name
    :param env_id: Gymnasium env id
    :param path: A zoo-format YAML file (default: the shipped file)
    :param conf_set: Shipped set used when ``path`` is None
    :param overrides: Keys replacing the entry's (raw YAML-style values)
    :param n_envs: Override the entry's ``n_envs``
    :param seed: Seed for the model and the envs
    :param verbose: Verbosity of the model
    :param device: Torch device
    :param tensorboard_log: Tensorboard folder
    :return: ``(model, settings)``; ``settings.n_timesteps`` is the training length, ``settings.callback`` the
        entry's callbacks (not instantiated)
    """
    path = hyperparams_path(algo, conf_set) if path is None else Path(path)
    hyperparams_dict = read_hyperparams_file(path)
    selected = select_entry(hyperparams_dict, env_id, path)
    entry = {**hyperparams_dict[selected], **(overrides or {})}
    raw = validate_entry(algo, entry, path=path, env=selected, required=REQUIRED_KEYS)
    kwargs, settings = split_hyperparams(resolve_hyperparams(algo, raw, path=path, env=selected))
    env = make_vec_env_from_hyperparams(env_id, settings, n_envs=n_envs, seed=seed)
    noise = action_noise(settings, env)
    if noise is not None:
        kwargs["action_noise"] = noise
    model = get_algorithm_class(algo)(
        env=env, seed=seed, verbose=verbose, device=device, tensorboard_log=tensorboard_log, **kwargs
    )
    return model, settings
