"""
Fuzz the sweep spec: bad values for every hyperparameter key PPODICE adds (the YAML-writable ones of
``test_fuzz_constructor.BAD``) and for every key of :data:`sb3_ppodice.common.ranges.RANGES`, under PPO and PPODICE,
are refused by ``sweep run --dry-run`` with exit 2 and a message that names the key, before anything is written.
Seeded: two draws per key and algorithm.
"""

import random
from pathlib import Path

import pytest
import yaml

from sb3_ppodice import cli
from sb3_ppodice.common.ranges import RANGES
from test_fuzz_constructor import BAD

NAN, INF = float("nan"), float("inf")
#: Out of range, non-finite, bool: per key of the range table
RANGE_BAD: dict[str, list[object]] = {
    key: [
        *([bounds.low - 1] if bounds.low is not None else []),
        *([bounds.low] if bounds.low is not None and bounds.low_open else []),
        *([bounds.high + 0.5] if bounds.high is not None else []),
        *([1.5] if bounds.integer else []),
        NAN,
        True,
    ]
    for key, bounds in RANGES.items()
}
#: Keys that are not hyperparameters of PPO / PPODICE (off-policy keys)
NOT_PPO = {"tau", "buffer_size"}


def _yaml_writable(value: object) -> bool:
    return (
        value is None
        or isinstance(value, (bool, int, float, str))
        or (
            isinstance(value, (list, dict))
            and all(_yaml_writable(v) for v in (value.values() if isinstance(value, dict) else value))
        )
    )


def _cases() -> list[tuple[str, str, object]]:
    rng = random.Random(0)
    cases = []
    for algo in ("ppo", "ppodice"):
        table = {key: values for key, values in RANGE_BAD.items() if key not in NOT_PPO}
        if algo == "ppodice":
            table.update(
                {key: [v for v in values if _yaml_writable(v) and v != "torch.nn.ReLU"] for key, values in BAD.items()}
            )
        for key, values in table.items():
            cases += [(algo, key, value) for value in rng.sample(values, min(2, len(values)))]
    return cases


@pytest.mark.parametrize("algo, key, value", _cases())
def test_a_bad_spec_value_is_refused_by_name(tmp_path: Path, algo: str, key: str, value: object, capsys) -> None:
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
    assert key in err and "Traceback" not in err, err
    assert not out.exists()


def test_the_range_table_is_fuzzed_for_both_algorithms() -> None:
    keys = {(algo, key) for algo, key, _ in _cases()}
    assert {("ppo", key) for key in RANGES if key not in NOT_PPO} <= keys
    assert {("ppodice", key) for key in set(BAD) | (set(RANGES) - NOT_PPO)} <= keys
