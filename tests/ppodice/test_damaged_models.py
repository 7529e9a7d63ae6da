"""A damaged model zip, or a damaged run file beside it, is named by ``load``, ``from_ppo`` and ``evaluate``."""

import re
import zipfile
from pathlib import Path

import pytest
from stable_baselines3 import PPO

from sb3_ppodice import PPODICE
from sb3_ppodice.common.model_zip import DamagedModelError, check_model_zip
from sb3_ppodice.experiments.evaluate import main

MEMBERS = ["data", "pytorch_variables.pth", "policy.pth", "policy.optimizer.pth", "discriminator.pth", "disc_optimizer.pth"]


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("saved")
    model = PPODICE("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, n_epochs=1, seed=0)
    model.save(folder / "model.zip")
    return folder / "model.zip"


def _with_member_cut(source: Path, target: Path, member: str) -> Path:
    """A copy of ``source`` whose ``member`` holds only the first half of its bytes (the zip itself is sound)."""
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for info in old.infolist():
            content = old.read(info.filename)
            new.writestr(info, content[: len(content) // 2] if info.filename == member else content)
    return target


def test_the_fixture_lists_every_member(saved: Path) -> None:
    assert sorted(check_model_zip(saved).members) == sorted([*MEMBERS, "_stable_baselines3_version", "system_info.txt"])
    assert check_model_zip(saved).saved_by_ppodice


@pytest.mark.parametrize("member", MEMBERS)
def test_load_names_the_damaged_member(saved: Path, tmp_path: Path, member: str) -> None:
    damaged = _with_member_cut(saved, tmp_path / "model.zip", member)
    with pytest.raises(DamagedModelError, match=f"member '{member}' of .*model.zip' is damaged") as info:
        PPODICE.load(damaged)
    assert "weights_only=False" not in str(info.value) and "weights_only" not in str(info.value)
    with pytest.raises(DamagedModelError, match=f"member '{member}'"):
        PPODICE.load(tmp_path / "model")  # SB3's spelling without .zip


@pytest.mark.parametrize("member", ["data", "policy.pth", "discriminator.pth"])
def test_evaluate_names_the_damaged_member(
    saved: Path, tmp_path: Path, member: str, capsys: pytest.CaptureFixture[str]
) -> None:
    damaged = _with_member_cut(saved, tmp_path / "model.zip", member)
    assert main([str(damaged), "--algo", "ppodice", "--env", "CartPole-v1", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert f"member '{member}'" in err and "Traceback" not in err and "weights_only" not in err


def test_a_file_cut_short_is_not_a_zip(saved: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.zip"
    cut.write_bytes(saved.read_bytes()[: saved.stat().st_size // 2])
    named = "cut.zip' (is not a readable model zip|has no 'data' member: it is cut short)"  # a torch member is a zip too
    with pytest.raises(DamagedModelError, match=named):
        PPODICE.load(cut)
    assert main([str(cut), "--algo", "ppodice", "--env", "CartPole-v1"]) == 2
    assert re.search(named, capsys.readouterr().err)


def test_a_zip_without_data_is_not_a_model(tmp_path: Path) -> None:
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(DamagedModelError, match="has no 'data' member"):
        check_model_zip(tmp_path / "other.zip")


def test_from_ppo_names_a_damaged_ppo_zip(tmp_path: Path) -> None:
    PPO("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, seed=0).save(tmp_path / "ppo.zip")
    damaged = _with_member_cut(tmp_path / "ppo.zip", tmp_path / "damaged.zip", "policy.pth")
    with pytest.raises(DamagedModelError, match=r"member 'policy\.pth' of .*damaged\.zip"):
        PPODICE.from_ppo(damaged)


def test_a_ppodice_zip_evaluated_as_ppo_is_refused_by_name(saved: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(saved), "--algo", "ppo", "--env", "CartPole-v1", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "--algo 'ppo'" in err and "saved by PPODICE" in err and "--algo ppodice" in err


@pytest.mark.parametrize(
    "name, text",
    [
        ("config.yml", "algo: [ppodice\n"),
        ("config.json", '{"algo": "ppo'),
        ("config.yml", "- a list\n"),
        ("CartPole-v1/args.yml", "algo: [ppodice\n"),  # an rl-zoo3 run folder
    ],
)
def test_a_damaged_run_file_is_named(
    saved: Path, tmp_path: Path, name: str, text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    model = tmp_path / "model.zip"
    model.write_bytes(saved.read_bytes())
    (tmp_path / name).parent.mkdir(exist_ok=True)
    (tmp_path / name).write_text(text)
    assert main([str(model), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert f"the run file '{tmp_path / name}' is damaged" in err and "Traceback" not in err
    # with --algo and --env given, the file is not needed and does not block the evaluation
    assert main([str(model), "--algo", "ppodice", "--env", "CartPole-v1", "--episodes", "1"]) == 0
