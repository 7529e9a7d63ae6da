"""The modules' old names (before the split into three products) still import, with a warning; nothing in the repo
uses them; and the moved classes keep the run ids their runs had."""

import pickle
import re
from pathlib import Path

import pytest

from sb3_ppodice import moved
from sb3_ppodice.experiments import expand, load_spec
from sb3_ppodice.experiments.config import LinearSchedule

REPO = Path(__file__).resolve().parents[2]


def test_a_schedule_pickled_under_the_old_module_loads_as_the_same_class() -> None:
    data = pickle.dumps(LinearSchedule(0.1), protocol=0)  # protocol 0 names the module as text
    old = data.replace(b"sb3_ppodice.experiments.config.schedules", b"sb3_ppodice.common.config")
    assert old != data
    with pytest.warns(DeprecationWarning, match="sb3_ppodice.common.config moved to sb3_ppodice.experiments.config"):
        loaded = pickle.loads(old)
    assert type(loaded) is LinearSchedule and loaded == LinearSchedule(0.1)


def test_old_names_map_to_the_new_modules() -> None:
    assert moved.new_name("sb3_ppodice.reinforce") == "sb3_ppodice.stepsize.reinforce"
    assert moved.new_name("sb3_ppodice.common.envs.ant_flip") == "sb3_ppodice.common.wrappers"  # the longest prefix
    assert moved.new_name("sb3_ppodice.experiments.stepsize.batched.spec") == "sb3_ppodice.stepsize.batched.spec"
    assert moved.new_name("sb3_ppodice.common.ranges") is None and moved.new_name("sb3_ppodice.experiments.plan") is None
    for new in {moved.new_name(old) for old in moved.MOVED}:
        assert (REPO / Path(*new.split("."))).with_suffix(".py").is_file() or (REPO / Path(*new.split("."))).is_dir(), new


def test_nothing_in_the_repo_imports_an_old_name() -> None:
    old = "|".join(re.escape(name) for name in moved.MOVED)
    pattern = re.compile(rf"^\s*(?:from|import)\s+({old})(?:\s|\.|$)", re.MULTILINE)
    sources = [*REPO.glob("sb3_ppodice/**/*.py"), *REPO.glob("devtools/**/*.py"), *REPO.glob("benchmarks/*.py")]
    sources += [path for path in REPO.glob("tests/**/*.py") if path.name != Path(__file__).name]
    found = [f"{path.relative_to(REPO)}: {match[1]}" for path in sources for match in pattern.finditer(path.read_text())]
    assert found == []


def test_the_moved_study_classes_keep_their_run_ids() -> None:
    """Ids of sweeps/stepsize_full.yml as they were before the move (REINFORCE and the squashed policy moved)."""
    ids = {run.run_id for run in expand(load_spec(REPO / "sb3_ppodice" / "sweeps" / "stepsize_full.yml"))}
    assert "reinforce/sb3_ppodice_TwoGoalDiscrete-v0/63b6f23f93/seed_0" in ids
    assert "ppo/sb3_ppodice_TwoGoal-v0/1beafcf48b/seed_0" in ids


@pytest.mark.parametrize(
    "old, name, new",
    [
        ("sb3_ppodice.ppodice.discriminator", "DiscriminatorTrainer", "sb3_ppodice.ppodice.disc_trainer"),
        ("sb3_ppodice.ppodice.discriminator", "adam_step_", "sb3_ppodice.ppodice.disc_trainer"),
        ("sb3_ppodice.ppodice.ppodice", "DISC_FEATURE_WINDOW", "sb3_ppodice.ppodice.disc_inputs"),
    ],
)
def test_names_split_out_of_a_module_still_import_with_a_warning(old: str, name: str, new: str) -> None:
    import importlib

    with pytest.warns(DeprecationWarning, match=f"{old}.{name} moved to {new}.{name}"):
        value = getattr(importlib.import_module(old), name)
    assert value is getattr(importlib.import_module(new), name)
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        importlib.import_module(old).not_a_name  # noqa: B018
