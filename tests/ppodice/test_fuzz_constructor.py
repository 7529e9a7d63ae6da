"""
Fuzz the constructor: for every parameter PPODICE adds to PPO's, random bad values of every class
(non-finite floats, bools where numbers are expected, wrong types, empty containers, out-of-range values) are
refused by a ValueError that names the parameter, before any model is built. Seeded; a few seconds.
"""

import random

import pytest

from fuzz_helpers import BAD, INF

from sb3_ppodice import PPODICE


def _draws(seed: int = 0, per_parameter: int = 3) -> list[tuple[str, object]]:
    rng = random.Random(seed)
    cases = []
    for name, values in BAD.items():
        cases += [(name, value) for value in rng.sample(values, min(per_parameter, len(values)))]
    return cases


def test_every_added_parameter_is_fuzzed() -> None:
    import inspect

    from stable_baselines3 import PPO

    added = set(inspect.signature(PPODICE.__init__).parameters) - set(inspect.signature(PPO.__init__).parameters)
    assert added - {"_init_setup_model"} <= set(BAD), sorted(added - set(BAD))


@pytest.mark.parametrize("name, value", [(name, value) for name, values in BAD.items() for value in values])
def test_each_bad_value_is_refused_by_name(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=name):
        PPODICE("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, **{name: value})


def test_random_combinations_name_a_bad_parameter() -> None:
    rng = random.Random(1)
    for _ in range(30):
        chosen = dict(rng.sample(_draws(rng.randrange(1000)), 3))
        with pytest.raises(ValueError) as error:
            PPODICE("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, **chosen)
        assert any(f"{name}=" in str(error.value) for name in chosen), (chosen, str(error.value))


#: PPO's numbers that SB3 lets through (or only asserts) and PPODICE refuses, from the shared range table
PPO_BAD: dict[str, list[object]] = {
    "learning_rate": [0.0, -1e-3, True],
    "n_steps": [0, -64, True],
    "batch_size": [0, 1, True],
    "n_epochs": [0, -1, True],
    "gae_lambda": [-0.1, 1.5, True],
    "clip_range": [0.0, -0.2, True],
    "clip_range_vf": [0.0, -0.1],
    "vf_coef": [-0.5, True],
    "max_grad_norm": [0.0, -1.0],
    "target_kl": [0.0, -0.01],
}


@pytest.mark.parametrize("name, value", [(name, value) for name, values in PPO_BAD.items() for value in values])
def test_ppo_numbers_out_of_range_are_refused_by_name(name: str, value: object) -> None:
    kwargs = {"n_steps": 64, "batch_size": 32, name: value}
    with pytest.raises(ValueError, match=f"{name}={value!r} must be"):
        PPODICE("MlpPolicy", "Pendulum-v1", **kwargs)


def test_numpy_numbers_are_checked_and_no_clipping_is_allowed() -> None:
    import numpy as np

    with pytest.raises(ValueError, match=r"n_steps=np\.int64\(0\) must be an integer >= 1"):
        PPODICE("MlpPolicy", "Pendulum-v1", n_steps=np.int64(0), batch_size=32)
    model = PPODICE("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, max_grad_norm=INF)  # SB3's "no clipping"
    assert model.max_grad_norm == INF
