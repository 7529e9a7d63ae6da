"""
Fuzz the sweep spec: under PPO and PPODICE, every boundary of every range of
:data:`sb3_ppodice.common.ranges.RANGES` that PPO takes is refused by ``sweep run --dry-run`` (exit 2, the key named,
"must be"), and seeded draws of the other classes of bad value (non-finite, bools, strings, and the YAML-writable
values of ``fuzz_helpers.BAD`` for the keys PPODICE adds) are refused naming the key, before anything is
written.
"""

import random
from pathlib import Path

import pytest
import yaml
from fuzz_helpers import BAD

from sb3_ppodice.common.ranges import PPO_RANGES, RANGES, Range
from sb3_ppodice.experiments import cli

NAN, INF = float("nan"), float("inf")
#: Keys of the range table that are not hyperparameters of PPO / PPODICE (the off-policy algorithms' keys)
NOT_PPO = {"tau", "buffer_size"}


def _outside(bounds: Range) -> list[object]:
    """Values just outside a range: below its low end (at it, when open), above its high end."""
    values: list[object] = []
    if bounds.low is not None:
        values.append(bounds.low if bounds.low_open else bounds.low - 1)
    if bounds.high is not None:
        values.append(bounds.high + 0.5)
    return values


def _range_cases() -> list[tuple[str, str, object, str]]:
    """Every boundary of every PPO-family range, under both algorithms: refused with "must be"."""
    cases = []
    for algo in ("ppo", "ppodice"):
        for key in sorted(set(RANGES) - NOT_PPO):
            bounds = PPO_RANGES.get(key) or RANGES[key]
            cases += [(algo, key, value, "must be") for value in _outside(bounds)]
    return cases


def _yaml_writable(value: object) -> bool:
    return (
        value is None
        or isinstance(value, (bool, int, float, str))
        or (
            isinstance(value, (list, dict))
            and all(_yaml_writable(v) for v in (value.values() if isinstance(value, dict) else value))
        )
    )


def _drawn_cases() -> list[tuple[str, str, object, str]]:
    """Seeded draws of the other classes (non-finite, bools, wrong types, unknown names): refused naming the key."""
    rng = random.Random(0)
    cases = []
    for algo in ("ppo", "ppodice"):
        table: dict[str, list[object]] = {
            key: [NAN, True, "x", *([2.5] if RANGES[key].integer else [])] for key in set(RANGES) - NOT_PPO
        }
        if algo == "ppodice":
            table.update(
                {key: [v for v in values if _yaml_writable(v) and v != "torch.nn.ReLU"] for key, values in BAD.items()}
            )
        for key, values in sorted(table.items()):
            cases += [(algo, key, value, "") for value in rng.sample(values, min(2, len(values)))]
    return cases


@pytest.mark.parametrize("algo, key, value, words", _range_cases() + _drawn_cases())
def test_a_bad_spec_value_is_refused_by_name(tmp_path: Path, algo: str, key: str, value: object, words: str, capsys) -> None:
    block = {"class": "sb3_ppodice.PPODICE"} if algo == "ppodice" else {}
    spec = {
        "name": "fuzz",
        "n_timesteps": 1024,
        "envs": ["CartPole-v1" if key != "disc_features_extractor_class" else "Pendulum-v1"],
        "seeds": [0],
        "algorithms": {algo: {**block, "hyperparams": {key: value}}},
    }
    path = tmp_path / "spec.yml"
    path.write_text(yaml.safe_dump(spec))
    out = tmp_path / "out"
    assert cli.main(["sweep", "run", str(path), "--dry-run", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert key in err and words in err and "Traceback" not in err, err
    assert not out.exists()


def test_the_range_table_is_fuzzed_for_both_algorithms() -> None:
    keys = {(algo, key) for algo, key, _, words in _range_cases() if words}
    assert {(algo, key) for algo in ("ppo", "ppodice") for key in set(RANGES) - NOT_PPO} == keys
    assert {("ppodice", key) for key in BAD} <= {(algo, key) for algo, key, _, _ in _drawn_cases()}
    assert ("ppo", "batch_size", 1, "must be") in _range_cases()  # PPO's own bound, not the general one
