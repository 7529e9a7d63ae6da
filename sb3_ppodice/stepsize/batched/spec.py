"""
``kind: stepsize_batched`` sweep specs: the step-size study on the batched engine.

A spec names the grid of panels (algorithm x policy x approximator x optimiser) and the agents of every panel:
``n`` step sizes drawn log-uniformly in ``[low, high]``, the same draws (and agent seeds) in every panel::

    name: stepsize_seed
    kind: stepsize_batched
    study:
      algorithms: [reinforce]
      policies: [softmax, squashed_gaussian]
      approximators: [linear, mlp]
      optimizers: [sgd, rmsprop, adam]
      step_sizes: {low: 1.0e-8, high: 1.0e4, n: 800}
      seed: 0
      n_episodes: 50
      threshold: 5.0
      max_iterations: 2000
      baseline: false
      rmsprop_beta: 0.05
      rmsprop_eps: 1.0e-8
      final_return: false
      final_episodes: 300
      ent_coef: 0.0
      dice: {gamma: 0.99, dice_lambda: target, target_divergence: 0.1, n_disc_steps: 1, recycle_threshold: 0.025}

Every key of ``study`` but ``step_sizes`` has the default shown above. ``final_return: true`` is the study's
final-return protocol: no early stop, every agent runs to ``max_iterations``, and the mean return of its last
``final_episodes`` episodes is recorded (``final_return_last``, NaN for an agent that diverged); ``success`` and
``iterations`` still record the first success, which equals the early-stopping run's. ``ent_coef`` is PPO's
entropy coefficient (softmax panels only; the study's Figure 5), hashed only where it is not 0. ``rmsprop_beta`` is
the study's RMSprop rate (``v <- v + beta (g^2 - v)``); version 0.1 used torch's default decay 0.99,
``rmsprop_beta: 0.01``. A panel's hash covers the RMSprop settings only for RMSprop panels, and only where they differ
from 0.01 / 1e-8: the panels computed before these keys existed keep their hashes. ``dice`` holds PPODICE's settings
(``algorithms: [ppodice]``, softmax policies only; :class:`~.dice.DiceSettings`; ``hidden`` defaults to a linear
discriminator on the tile coding and 2 x 32 on the position); only PPODICE panels hash it.
"""

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import Field, ValidationError

from sb3_ppodice.experiments.spec import Block, Count, SpecError
from sb3_ppodice.experiments.spec_checks import validation_error
from sb3_ppodice.stepsize.batched.dice import DiceSettings
from sb3_ppodice.stepsize.batched.engine import ALGORITHMS, PPO_FAMILY, PanelConfig, agent_seeds
from sb3_ppodice.stepsize.batched.optim import OPTIMIZERS, RMSPROP_EPS, STUDY_RMSPROP_BETA, TORCH_RMSPROP_BETA
from sb3_ppodice.stepsize.batched.policies import APPROXIMATORS, POLICIES, Policy
from sb3_ppodice.stepsize.batched.ppo import PPOSettings

__all__ = [
    "KIND",
    "BatchedFile",
    "BatchedSpec",
    "BatchedStudy",
    "Panel",
    "load_batched_spec",
    "log_uniform",
    "parse_batched_spec",
]

KIND = "stepsize_batched"
#: Bumped whenever the engine's numbers change, so that a resumed sweep reruns panels computed before
ENGINE_VERSION = 1

_StepSize = Annotated[float, Field(gt=0, allow_inf_nan=False)]


def _names(allowed: tuple[str, ...], what: str) -> Any:
    """A non-empty list of ``allowed`` names (each a panel axis), defaulting to all of them."""
    return Field(list(allowed), min_length=1, description=f"the {what} of the panels (one panel per combination)")


class StepSizes(Block):
    """``study.step_sizes``: ``n`` step sizes drawn log-uniformly in ``[low, high]``, the same in every panel."""

    low: _StepSize = Field(description="the smallest step size (> 0)")
    high: _StepSize = Field(description="the largest step size (> low)")
    n: Count = Field(description="agents per panel")


class DiceBlock(Block):
    """``study.dice``: PPODICE's settings on the engine (PPODICE's defaults, with the divergence's own discount)."""

    gamma: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = Field(
        0.99, description="the divergence's discount, in [0, 1) (the study's PPO keeps gamma = 1)"
    )
    dice_lambda: Any = Field(
        "target", description="'target' (one lambda per update, held near target_divergence) or a fixed float >= 0"
    )  # checked by parse_batched_spec: a union's pydantic error names the union's member, not the key
    target_divergence: Annotated[float, Field(gt=0, allow_inf_nan=False)] = Field(
        0.1, description="the divergence per update the target mode holds (> 0)"
    )
    n_disc_steps: Annotated[int, Field(ge=1)] = Field(1, description="K, discriminator steps per minibatch")
    recycle_threshold: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] | None = Field(
        0.025, description="ReDo's threshold for dormant discriminator units, in [0, 1), or null (no recycling)"
    )
    hidden: list[Annotated[int, Field(ge=1)]] | None = Field(
        None, description="the discriminator's hidden layers (null: linear on the tiles, [32, 32] on the position)"
    )
    divergence_estimator: Literal["joint", "chain"] = Field(
        "joint",
        description="'joint' (a discriminator on state-action pairs) or 'chain' (PPODICE's divergence_estimator='chain':"
        " a state-only discriminator plus the policy's closed-form KL per state)",
    )


class BatchedStudy(Block):
    """The ``study`` block of a ``kind: stepsize_batched`` spec."""

    algorithms: list[Literal[ALGORITHMS]] = Field(  # type: ignore[valid-type]
        ["reinforce"],
        min_length=1,
        description="the algorithms of the panels (ppo: 10 epochs of minibatches of 64, clip 0.2, GAE lambda 1;"
        " ppodice: ppo with PPODICE's regulariser, study.dice)",
    )
    policies: list[Literal[POLICIES]] = _names(POLICIES, "policies")  # type: ignore[valid-type]
    approximators: list[Literal[APPROXIMATORS]] = _names(APPROXIMATORS, "approximators")  # type: ignore[valid-type]
    optimizers: list[Literal[tuple(OPTIMIZERS)]] = _names(tuple(OPTIMIZERS), "optimizers")  # type: ignore[valid-type]
    step_sizes: StepSizes = Field(description="mapping {low, high, n}, required")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="seed of the step-size draws and of the agents")
    n_episodes: Annotated[int, Field(ge=2)] = Field(50, description="episodes per iteration")
    threshold: Annotated[float, Field(allow_inf_nan=False)] = Field(
        5.0, description="return threshold of the rule mean - 3 sd / sqrt(n_episodes) >= threshold"
    )
    max_iterations: Annotated[int, Field(ge=1)] = Field(2000, description="iteration cap")
    baseline: bool = Field(
        False, description="a learned state-value baseline for REINFORCE (same approximator); PPO always learns one"
    )
    rmsprop_beta: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = Field(
        STUDY_RMSPROP_BETA,
        description="RMSprop's rate in v <- v + beta (g^2 - v), in (0, 1]: the study's 0.05 (torch's decay 0.99 is 0.01)",
    )
    rmsprop_eps: Annotated[float, Field(gt=0, allow_inf_nan=False)] = Field(
        RMSPROP_EPS, description="RMSprop's eps in g / (sqrt(v) + eps)"
    )
    final_return: bool = Field(
        False, description="no early stop: run every agent to the cap and record the mean of its last episodes' returns"
    )
    final_episodes: Annotated[int, Field(ge=1)] = Field(300, description="episodes of the final return (final_return)")
    ent_coef: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        0.0, description="PPO's entropy coefficient (softmax policies only)"
    )
    dice: DiceBlock = Field(default_factory=DiceBlock, description="PPODICE's settings (algorithms with ppodice)")


class BatchedFile(Block):
    """A ``kind: stepsize_batched`` spec file."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[^/]+$")] = Field(description="the sweep's name (no '/')")
    kind: Literal["stepsize_batched"] = Field(description="stepsize_batched")
    description: str = Field("", description="free text")
    study: BatchedStudy = Field(description="the panels and their agents")


def log_uniform(low: float, high: float, n: int, seed: int) -> tuple[float, ...]:
    """
    :return: ``n`` step sizes drawn log-uniformly in ``[low, high]`` from ``numpy.random.default_rng(seed)``, in
        drawing order (agent ``i`` gets draw ``i``, so a larger ``n`` keeps the first agents' step sizes)
    """
    u = np.random.default_rng(seed).uniform(size=n)
    values = np.exp(math.log(low) + u * (math.log(high) - math.log(low)))
    return tuple(float(v) for v in np.clip(values, low, high))


@dataclass(frozen=True)
class Panel:
    """
    One panel: every agent of the spec with one algorithm, policy, approximator and optimiser.

    :param algorithm: ``"reinforce"``
    :param policy: ``"softmax"`` or ``"squashed_gaussian"``
    :param approximator: ``"linear"`` or ``"mlp"``
    :param optimizer: ``"sgd"``, ``"rmsprop"`` or ``"adam"``
    """

    algorithm: str
    policy: str
    approximator: str
    optimizer: str

    @property
    def name(self) -> str:
        """Folder name, e.g. ``reinforce-softmax-linear-adam``"""
        return f"{self.algorithm}-{self.policy}-{self.approximator}-{self.optimizer}"


@dataclass(frozen=True)
class BatchedSpec:
    """A validated ``stepsize_batched`` spec (see the module docstring for the keys)."""

    name: str
    description: str
    algorithms: tuple[str, ...]
    policies: tuple[str, ...]
    approximators: tuple[str, ...]
    optimizers: tuple[str, ...]
    low: float
    high: float
    n: int
    seed: int
    n_episodes: int
    threshold: float
    max_iterations: int
    baseline: bool
    rmsprop_beta: float = STUDY_RMSPROP_BETA
    rmsprop_eps: float = RMSPROP_EPS
    final_return: bool = False
    final_episodes: int = 300
    ent_coef: float = 0.0
    dice: DiceSettings = field(default_factory=DiceSettings)

    @property
    def panels(self) -> list[Panel]:
        """Every panel, algorithm-major"""
        return [
            Panel(a, p, f, o)
            for a in self.algorithms
            for p in self.policies
            for f in self.approximators
            for o in self.optimizers
        ]

    @property
    def step_sizes(self) -> tuple[float, ...]:
        """Agent ``i``'s step size (the same in every panel)"""
        return log_uniform(self.low, self.high, self.n, self.seed)

    @property
    def seeds(self) -> tuple[int, ...]:
        """Agent ``i``'s seed (the same in every panel)"""
        return agent_seeds(self.seed, self.n)

    def panel_config(self, panel: Panel) -> PanelConfig:
        """:return: The engine's configuration of ``panel``"""
        return PanelConfig(
            Policy(panel.policy, panel.approximator, baseline=self.baseline or panel.algorithm in PPO_FAMILY),
            panel.optimizer,
            self.step_sizes,
            self.seeds,
            algorithm=panel.algorithm,
            n_episodes=self.n_episodes,
            threshold=self.threshold,
            max_iterations=self.max_iterations,
            rmsprop_beta=self.rmsprop_beta,
            rmsprop_eps=self.rmsprop_eps,
            stop_at_threshold=not self.final_return,
            final_episodes=self.final_episodes,
            ppo=PPOSettings(ent_coef=self.ent_coef),
            dice=self.dice,
        )

    def panel_hash(self, panel: Panel) -> str:
        """:return: A hash of everything that determines the panel's results (a changed spec reruns the panel)"""
        grid = ("name", "description", "algorithms", "policies", "approximators", "optimizers")
        settings = {key: value for key, value in asdict(self).items() if key not in grid}
        rmsprop = {"rmsprop_beta": settings.pop("rmsprop_beta"), "rmsprop_eps": settings.pop("rmsprop_eps")}
        if panel.optimizer == "rmsprop" and rmsprop != {"rmsprop_beta": TORCH_RMSPROP_BETA, "rmsprop_eps": RMSPROP_EPS}:
            settings.update(rmsprop)  # the panels computed before these keys existed ran 0.01 / 1e-8: same hashes
        final = {"final_return": settings.pop("final_return"), "final_episodes": settings.pop("final_episodes")}
        if final["final_return"]:
            settings.update(final)  # early-stopping panels keep the hashes they had before the mode existed
        ent_coef = settings.pop("ent_coef")
        if ent_coef != 0 and panel.algorithm in PPO_FAMILY:
            settings["ent_coef"] = ent_coef
        dice = settings.pop("dice")
        if panel.algorithm == "ppodice":  # the other panels keep the hashes they had before PPODICE existed
            if dice["divergence_estimator"] == "joint":
                del dice["divergence_estimator"]  # the joint panels keep the hashes they had before the chain rule
            settings["dice"] = dice
        settings.update(panel=asdict(panel), engine=ENGINE_VERSION)
        return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def parse_batched_spec(data: Any, source: str | None = None) -> BatchedSpec:
    """
    :param data: The spec's YAML, loaded
    :param source: The file, for messages
    :raises SpecError: Naming the key, the bad value and what is allowed
    """
    try:
        spec = BatchedFile.model_validate(data)
    except ValidationError as error:
        raise validation_error(error, source, BatchedFile) from None
    study, steps = spec.study, spec.study.step_sizes
    if not steps.low < steps.high:
        raise SpecError("study.step_sizes", f"need low < high, got low={steps.low!r}, high={steps.high!r}", source)
    for axis in ("algorithms", "policies", "approximators", "optimizers"):
        names = getattr(study, axis)
        if len(set(names)) != len(names):
            raise SpecError(f"study.{axis}", f"duplicates in {names}", source)
    if study.ent_coef != 0 and (not set(study.algorithms) & set(PPO_FAMILY) or "squashed_gaussian" in study.policies):
        raise SpecError(
            "study.ent_coef",
            f"{study.ent_coef!r} needs algorithms with ppo or ppodice and policies [softmax] only (the bonus is PPO's,"
            " and implemented for the softmax policy)",
            source,
        )
    lam = study.dice.dice_lambda
    fixed = not isinstance(lam, bool) and isinstance(lam, (int, float)) and math.isfinite(lam) and lam >= 0
    if lam != "target" and not fixed:
        raise SpecError("study.dice.dice_lambda", f"{lam!r} is not 'target' or a finite float >= 0", source)
    if "ppodice" in study.algorithms and "squashed_gaussian" in study.policies:
        raise SpecError(
            "study.policies",
            f"{study.policies} with algorithm ppodice: PPODICE on the engine is implemented for [softmax] only",
            source,
        )
    return BatchedSpec(
        name=spec.name,
        description=spec.description,
        algorithms=tuple(study.algorithms),
        policies=tuple(study.policies),
        approximators=tuple(study.approximators),
        optimizers=tuple(study.optimizers),
        low=float(steps.low),
        high=float(steps.high),
        n=steps.n,
        seed=study.seed,
        n_episodes=study.n_episodes,
        threshold=float(study.threshold),
        max_iterations=study.max_iterations,
        baseline=study.baseline,
        rmsprop_beta=float(study.rmsprop_beta),
        rmsprop_eps=float(study.rmsprop_eps),
        final_return=study.final_return,
        final_episodes=study.final_episodes,
        ent_coef=float(study.ent_coef),
        dice=DiceSettings(
            gamma=float(study.dice.gamma),
            hidden=None if study.dice.hidden is None else tuple(study.dice.hidden),
            n_disc_steps=study.dice.n_disc_steps,
            dice_lambda=study.dice.dice_lambda if isinstance(study.dice.dice_lambda, str) else float(study.dice.dice_lambda),
            target_divergence=float(study.dice.target_divergence),
            recycle_threshold=None if study.dice.recycle_threshold is None else float(study.dice.recycle_threshold),
            divergence_estimator=study.dice.divergence_estimator,
        ),
    )


def load_batched_spec(path: str | Path) -> BatchedSpec:
    """:raises SpecError: If the file is missing, no YAML, or an invalid spec"""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as error:
        raise SpecError("(file)", f"cannot read {path}: {error.strerror}", str(path)) from None
    except yaml.YAMLError as error:
        raise SpecError("(file)", f"not valid YAML: {error}", str(path)) from None
    return parse_batched_spec(data, str(path))
