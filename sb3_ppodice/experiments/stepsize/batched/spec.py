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

Every key of ``study`` but ``step_sizes`` has the default shown above.
"""

import difflib
import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sb3_ppodice.experiments.spec import SpecError
from sb3_ppodice.experiments.stepsize.batched.engine import ALGORITHMS, PanelConfig, agent_seeds
from sb3_ppodice.experiments.stepsize.batched.optim import OPTIMIZERS
from sb3_ppodice.experiments.stepsize.batched.policies import APPROXIMATORS, POLICIES, Policy

__all__ = ["KIND", "STUDY_KEYS", "BatchedSpec", "Panel", "load_batched_spec", "log_uniform", "parse_batched_spec"]

KIND = "stepsize_batched"
#: Bumped whenever the engine's numbers change, so that a resumed sweep reruns panels computed before
ENGINE_VERSION = 1
TOP_KEYS = ("name", "kind", "description", "study")
#: The keys of the ``study`` block and what each allows
STUDY_KEYS: dict[str, str] = {
    "algorithms": f"non-empty list of {list(ALGORITHMS)}; default [reinforce] (ppo: softmax or Gaussian, 10 epochs of"
    " minibatches of 64, clip 0.2, GAE lambda 1)",
    "policies": f"non-empty list of {list(POLICIES)}; default both",
    "approximators": f"non-empty list of {list(APPROXIMATORS)}; default both",
    "optimizers": f"non-empty list of {list(OPTIMIZERS)}; default all three",
    "step_sizes": "mapping {low, high, n}: n step sizes drawn log-uniformly in [low, high] (0 < low < high), required",
    "seed": "non-negative integer: seed of the step-size draws and of the agents; default 0",
    "n_episodes": "episodes per iteration, an integer >= 2; default 50",
    "threshold": "return threshold of the rule mean - 3 sd / sqrt(n_episodes) >= threshold; default 5.0",
    "max_iterations": "iteration cap, a positive integer; default 2000",
    "baseline": "true or false: a learned state-value baseline for REINFORCE (same approximator); default false"
    " (PPO always learns its value function)",
}


def _hint(value: Any) -> str:
    if isinstance(value, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", value.strip()):
        return f" (YAML 1.1 reads {value} as a string: write it with a dot and a signed exponent, e.g. 1.0e-8)"
    return ""


def _unknown(data: Mapping[str, Any], allowed: Any, where: str, source: str | None) -> None:
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), list(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SpecError(f"{where}{key}", f"unknown key{hint}; allowed: {sorted(allowed)}", source)


def _number(value: Any, key: str, source: str | None, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (positive and value <= 0):
        raise SpecError(key, f"{value!r} is not a {'positive ' if positive else ''}finite number{_hint(value)}", source)
    return float(value)


def _integer(value: Any, key: str, source: str | None, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SpecError(key, f"{value!r} is not an integer >= {minimum}{_hint(value)}", source)
    return value


def _names(value: Any, key: str, allowed: tuple[str, ...], source: str | None) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise SpecError(key, f"{value!r}: expected a non-empty list of {list(allowed)}", source)
    for index, name in enumerate(value):
        if name not in allowed:
            close = difflib.get_close_matches(str(name), list(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SpecError(f"{key}[{index}]", f"{name!r}{hint}; allowed: {list(allowed)}", source)
    if len(set(value)) != len(value):
        raise SpecError(key, f"duplicates in {value}", source)
    return tuple(value)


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
            Policy(panel.policy, panel.approximator, baseline=self.baseline or panel.algorithm == "ppo"),
            panel.optimizer,
            self.step_sizes,
            self.seeds,
            algorithm=panel.algorithm,
            n_episodes=self.n_episodes,
            threshold=self.threshold,
            max_iterations=self.max_iterations,
        )

    def panel_hash(self, panel: Panel) -> str:
        """:return: A hash of everything that determines the panel's results (a changed spec reruns the panel)"""
        grid = ("name", "description", "algorithms", "policies", "approximators", "optimizers")
        settings = {key: value for key, value in asdict(self).items() if key not in grid}
        settings.update(panel=asdict(panel), engine=ENGINE_VERSION)
        return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def parse_batched_spec(data: Any, source: str | None = None) -> BatchedSpec:
    """
    :param data: The spec's YAML, loaded
    :param source: The file, for messages
    :raises SpecError: Naming the key, the bad value and what is allowed
    """
    if not isinstance(data, Mapping):
        raise SpecError("(top level)", f"expected a mapping, got {type(data).__name__}", source)
    _unknown(data, TOP_KEYS, "", source)
    if data.get("kind") != KIND:
        raise SpecError("kind", f"{data.get('kind')!r}; this parser reads kind: {KIND}", source)
    name = data.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise SpecError("name", f"{name!r}: expected a non-empty string without '/'", source)
    study = data.get("study")
    if not isinstance(study, Mapping):
        raise SpecError("study", f"expected a mapping with the keys {sorted(STUDY_KEYS)}, got {study!r}", source)
    _unknown(study, STUDY_KEYS, "study.", source)
    if "step_sizes" not in study:
        raise SpecError("study.step_sizes", "missing: give {low, high, n}", source)
    steps = study["step_sizes"]
    if not isinstance(steps, Mapping):
        raise SpecError("study.step_sizes", f"expected a mapping {{low, high, n}}, got {steps!r}", source)
    _unknown(steps, ("low", "high", "n"), "study.step_sizes.", source)
    for key in ("low", "high", "n"):
        if key not in steps:
            raise SpecError(f"study.step_sizes.{key}", "missing", source)
    low = _number(steps["low"], "study.step_sizes.low", source, positive=True)
    high = _number(steps["high"], "study.step_sizes.high", source, positive=True)
    if not low < high:
        raise SpecError("study.step_sizes", f"need low < high, got low={low!r}, high={high!r}", source)
    baseline = study.get("baseline", False)
    if not isinstance(baseline, bool):
        raise SpecError("study.baseline", f"{baseline!r}: expected true or false", source)
    return BatchedSpec(
        name=name,
        description=str(data.get("description", "")),
        algorithms=_names(study.get("algorithms", ["reinforce"]), "study.algorithms", ALGORITHMS, source),
        policies=_names(study.get("policies", list(POLICIES)), "study.policies", POLICIES, source),
        approximators=_names(study.get("approximators", list(APPROXIMATORS)), "study.approximators", APPROXIMATORS, source),
        optimizers=_names(study.get("optimizers", list(OPTIMIZERS)), "study.optimizers", tuple(OPTIMIZERS), source),
        low=low,
        high=high,
        n=_integer(steps["n"], "study.step_sizes.n", source, 1),
        seed=_integer(study.get("seed", 0), "study.seed", source, 0),
        n_episodes=_integer(study.get("n_episodes", 50), "study.n_episodes", source, 2),
        threshold=_number(study.get("threshold", 5.0), "study.threshold", source),
        max_iterations=_integer(study.get("max_iterations", 2000), "study.max_iterations", source, 1),
        baseline=baseline,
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
