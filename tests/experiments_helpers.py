"""Helpers for the experiments tests (not a test module): tiny sweep specs and an algorithm that crashes."""

import importlib.util
import os
import signal
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3 import PPO

TESTS = Path(__file__).resolve().parent


def load_script(name: str) -> Any:
    """Import ``benchmarks/<name>.py`` (a script, not a package module) and return it."""
    path = TESTS.parent / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class CrashingPPO(PPO):
    """PPO whose process dies by SIGKILL while building the model (stands for a segfault or an OOM kill)."""

    def _setup_model(self) -> None:
        os.kill(os.getpid(), signal.SIGKILL)


class FailingPPO(PPO):
    """PPO whose first update raises: a failure no plan-time check can see (the values are all valid)."""

    def train(self) -> None:
        raise ValueError("FailingPPO: boom in the first update")


def write_spec(folder: Path, name: str = "tiny", **changes) -> Path:
    """A tiny CartPole sweep spec (zoo CartPole settings: 8 envs x 32 steps per rollout)."""
    spec = {
        "name": name,
        "n_timesteps": 1024,
        "envs": ["CartPole-v1"],
        "seeds": [0, 1],
        "evaluation": {"freq": 512, "n_episodes": 2},
        "algorithms": {"ppo": {}, "ppodice": {}},
    }
    spec.update(changes)
    path = folder / f"{name}.yml"
    path.write_text(yaml.safe_dump(spec))
    return path


def child_env(monkeypatch) -> None:
    """Let run subprocesses import this module (for ``class: experiments_helpers.CrashingPPO``)."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")])))
