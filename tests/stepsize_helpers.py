"""Helpers for the step-size panel tests (not a test module): a tiny panel, a tiny sweep spec, result comparison."""

import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.logger import Logger

from sb3_ppodice.stepsize.batched.checkpoint import PanelState, save_state
from sb3_ppodice.stepsize.batched.dice_settings import DiceSettings
from sb3_ppodice.stepsize.batched.engine import PanelConfig, PanelResult, agent_seeds
from sb3_ppodice.stepsize.batched.optim import OPTIMIZERS, torch_kwargs
from sb3_ppodice.stepsize.batched.policies import Policy
from sb3_ppodice.stepsize.batched.spec import BatchedSpec, load_batched_spec
from sb3_ppodice.stepsize.envs import TWO_GOAL_DISCRETE_ID, TWO_GOAL_ID, TileCodingWrapper

#: A panel hash for files written outside a sweep
HASH = "0123456789abcdef"

#: One tiny panel (softmax on the network with Adam: 6 agents, 6 iterations of 4 episodes)
SPEC: dict[str, Any] = {
    "name": "tiny",
    "kind": "stepsize_batched",
    "study": {
        "policies": ["softmax"],
        "approximators": ["mlp"],
        "optimizers": ["adam"],
        "step_sizes": {"low": 1e-3, "high": 10.0, "n": 6},
        "n_episodes": 4,
        "max_iterations": 6,
    },
}


def tiny_spec(folder: Path, **study) -> tuple[Path, BatchedSpec]:
    """Write :data:`SPEC` (its ``study`` entries overridden by ``study``) to ``folder/spec.yml``.

    :return: The spec file's path (for the CLI) and the loaded spec
    """
    path = folder / "spec.yml"
    path.write_text(yaml.safe_dump({**SPEC, "study": {**SPEC["study"], **study}}))
    return path, load_batched_spec(path)


def tiny_config(policy: Policy, optimizer: str, **kwargs) -> PanelConfig:
    """:return: 6 agents with step sizes from 1e-3 to 30, 4 episodes per iteration, 8 iterations unless given"""
    step_sizes = np.geomspace(1e-3, 30.0, 6)
    settings = {"n_episodes": 4, "max_iterations": 8, **kwargs}
    return PanelConfig(policy, optimizer, tuple(float(x) for x in step_sizes), agent_seeds(5, 6), **settings)


def assert_same(a: PanelResult, b: PanelResult) -> None:
    """Every agent column, every curve and the step counters equal, bit for bit."""
    for key in a.agents:
        assert np.array_equal(a.agents[key], b.agents[key], equal_nan=True), key
    for key in a.curves:
        assert np.array_equal(a.curves[key], b.curves[key], equal_nan=True), key
    assert (a.agent_steps, a.agent_steps_skipped, a.iterations_run) == (b.agent_steps, b.agent_steps_skipped, b.iterations_run)


def saving_at(path, iteration: int, panel_hash: str = HASH):
    """:return: A ``train_panel`` checkpoint callback that saves the state after ``iteration`` to ``path``"""

    def checkpoint(state: PanelState) -> None:
        if state.iteration == iteration:
            save_state(path, state, panel_hash)

    return checkpoint


#: The three cases a bit-for-bit test runs: (policy, optimizer, algorithm)
CASES = [
    (Policy("softmax", "linear"), "sgd", "reinforce"),  # the tile gradient, fast-forwarded agents
    (Policy("squashed_gaussian", "mlp"), "adam", "reinforce"),  # autograd, normal noise, Adam's moments
    (Policy("softmax", "linear", baseline=True), "adam", "ppo"),  # minibatch shuffles, per-agent step counts
    (Policy("softmax", "mlp", baseline=True), "adam", "ppodice"),  # discriminators, their Adam, lambdas, recycling
    (Policy("softmax", "linear", baseline=True), "sgd", "ppodice_chain"),  # the chain rule: tile state discriminator
]
CASE_IDS = [
    "softmax-linear-sgd",
    "gaussian-mlp-adam",
    "ppo-softmax-linear-adam",
    "ppodice-softmax-mlp-adam",
    "ppodice-chain-softmax-linear-sgd",
]


def case_config(case: tuple[Policy, str, str]) -> PanelConfig:
    """:return: The tiny panel of a case (PPO and PPODICE at 4 iterations, they are slower; ``ppodice_chain``: PPODICE
    with the chain rule)"""
    policy, optimizer, algorithm = case
    iterations = 8 if algorithm == "reinforce" else 4
    if algorithm == "ppodice_chain":
        dice = DiceSettings(divergence_estimator="chain")
        return tiny_config(policy, optimizer, algorithm="ppodice", dice=dice, max_iterations=iterations)
    return tiny_config(policy, optimizer, algorithm=algorithm, max_iterations=iterations)


def study_model(model_class: type, policy: Policy, optimizer: str, learning_rate: float, n_steps: int, **kwargs: Any) -> Any:
    """
    An SB3 PPO-family model with the study's PPO settings on the two-goal env of ``policy`` (tile-coded for the linear
    approximator: ``net_arch=[]``; else 2 x 32 ReLU), ``n_steps`` steps per rollout, seed 0, no logger output.

    :param kwargs: The model's other arguments (``ent_coef``, PPODICE's)
    """
    env = gym.make(TWO_GOAL_DISCRETE_ID if policy.discrete else TWO_GOAL_ID)
    if policy.approximator == "linear":
        env = TileCodingWrapper(env)
        policy_kwargs: dict = {"net_arch": []}
    else:
        policy_kwargs = {"net_arch": [32, 32], "activation_fn": th.nn.ReLU}
    policy_kwargs["optimizer_class"] = OPTIMIZERS[optimizer][0]
    policy_kwargs["optimizer_kwargs"] = torch_kwargs(optimizer)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a buffer size that is no multiple of the minibatch: on purpose
        model = model_class(
            "MlpPolicy",
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=64,
            n_epochs=10,
            gamma=1.0,
            gae_lambda=1.0,
            vf_coef=0.5,
            max_grad_norm=0.5,
            policy_kwargs=policy_kwargs,
            seed=0,
            device="cpu",
            **kwargs,
        )
    model.set_logger(Logger(folder=None, output_formats=[]))  # records, writes nothing (configure(None) makes a /tmp folder)
    return model
