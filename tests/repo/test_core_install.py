"""The algorithm alone installs and imports light: no harness package is needed for PPODICE."""

import configparser
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
#: What the harness needs and the algorithm does not (stable-baselines3 2.9 requires none of them either)
HARNESS_ONLY = ("scipy", "pandas", "pyarrow", "matplotlib", "pydantic", "tabulate", "mujoco", "Box2D")


def _requirements(section: str, key: str) -> list[str]:
    parser = configparser.ConfigParser()
    parser.read(REPO / "setup.cfg")
    lines = [line.split("#")[0].strip() for line in parser[section][key].splitlines()]
    return [line for line in lines if line]


def test_install_requires_is_the_algorithm_only() -> None:
    requirements = " ".join(_requirements("options", "install_requires")).lower()
    for name in (*HARNESS_ONLY, "[mujoco", "box2d]"):
        assert name.lower() not in requirements, name
    experiments = " ".join(_requirements("options.extras_require", "experiments")).lower()
    for name in ("scipy", "pandas", "pyarrow", "matplotlib", "pydantic", "tabulate"):
        assert name in experiments, name
    assert "gymnasium[mujoco]" in " ".join(_requirements("options.extras_require", "mujoco"))
    assert "gymnasium[box2d]" in " ".join(_requirements("options.extras_require", "box2d"))


def test_all_is_every_other_extra() -> None:
    parser = configparser.ConfigParser()
    parser.read(REPO / "setup.cfg")
    extras = set(parser["options.extras_require"]) - {"all", "tests", "parquet", "plots"}
    assert extras == {"experiments", "mujoco", "box2d", "zoo", "ray", "atari"}
    everything = " ".join(_requirements("options.extras_require", "all")).replace("gymnasium[mujoco,box2d]", "")
    for extra in extras:
        for requirement in _requirements("options.extras_require", extra):
            name = requirement.replace("gymnasium[mujoco]", "").replace("gymnasium[box2d]", "")
            assert name in everything, (extra, requirement)


def test_training_ppodice_imports_no_harness_package() -> None:
    """Neither the harness's packages nor the harness or the study themselves (the study's env ids are strings)."""
    code = (
        "import sys\n"
        "from sb3_ppodice import PPODICE\n"
        "PPODICE('MlpPolicy', 'CartPole-v1', n_steps=64, batch_size=64, n_epochs=1, seed=0).learn(64)\n"
        f"print(sorted(name for name in {HARNESS_ONLY!r} if name in sys.modules))\n"
        "print(sorted(name for name in sys.modules if name.startswith(('sb3_ppodice.experiments', 'sb3_ppodice.stepsize'))))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    packages, rooms = result.stdout.strip().splitlines()[-2:]
    assert packages == "[]", result.stdout + result.stderr
    assert rooms == "[]", "training PPODICE imported the harness or the study: " + rooms


def test_the_command_line_names_the_missing_extra() -> None:
    # the harness's first import fails as it would without the extra
    code = (
        "import sys\n"
        "sys.modules['pydantic'] = None\n"
        "from sb3_ppodice.experiments import cli\n"
        "sys.exit(cli.main(['sweep', 'run', 'quick', '--dry-run']))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert "pip install 'sb3-ppodice[experiments]'" in result.stderr and "pydantic" in result.stderr
