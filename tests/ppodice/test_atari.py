"""
PPODICE on a real ALE game: CnnPolicy with the discriminator's own Nature CNN trains, saves, loads and
predicts the same actions. Needs the ``atari`` extra (ale-py, which ships the ROMs, and OpenCV for SB3's
``AtariWrapper``); ``.ci/run`` installs it and sets ``SB3_PPODICE_REQUIRE_EXTRAS=1``, under which a missing package
fails these tests instead of skipping them.
"""

from pathlib import Path

import numpy as np
import pytest
from extras import skip_unless

skip_unless("atari", "ale_py", "cv2")

import gymnasium as gym  # noqa: E402
from stable_baselines3.common.env_util import make_atari_env  # noqa: E402
from stable_baselines3.common.torch_layers import NatureCNN  # noqa: E402
from stable_baselines3.common.vec_env import VecFrameStack  # noqa: E402

from sb3_ppodice import PPODICE  # noqa: E402

ENV_ID = "PongNoFrameskip-v4"


def _env(seed: int = 0) -> VecFrameStack:
    import ale_py

    gym.register_envs(ale_py)
    return VecFrameStack(make_atari_env(ENV_ID, n_envs=2, seed=seed), n_stack=4)


@pytest.fixture(scope="module")
def trained() -> PPODICE:
    model = PPODICE("CnnPolicy", _env(), n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    return model.learn(256)


def test_cnn_policy_trains_on_a_real_game(trained: PPODICE) -> None:
    assert trained.num_timesteps == 256
    # the default for images: an MLP on the policy's detached Nature CNN features, no second CNN
    assert trained.disc_input == "policy_features" and trained.disc_trainer.fast
    assert trained.discriminator.features_extractor.features_dim == 512
    assert not any(isinstance(module, NatureCNN) for module in trained.discriminator.modules())
    values = trained.logger.name_to_value
    for key in ("train/divergence", "train/divergence_heldout", "train/disc_active_fraction", "train/dice_lambda"):
        assert np.isfinite(values[key]), key


def test_save_load_predict(trained: PPODICE, tmp_path: Path) -> None:
    env = _env(seed=1)
    obs = env.reset()
    before, _ = trained.predict(obs, deterministic=True)
    trained.save(tmp_path / "pong.zip")
    loaded = PPODICE.load(tmp_path / "pong.zip", env=env, device="cpu")
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, after)
    for key, value in trained.discriminator.state_dict().items():
        np.testing.assert_array_equal(value.cpu().numpy(), loaded.discriminator.state_dict()[key].cpu().numpy(), key)
    loaded.learn(64)  # and it trains on
    env.close()


def test_the_authors_separate_cnn_discriminator_on_a_real_game() -> None:
    model = PPODICE("CnnPolicy", _env(), n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu", disc_input="observation")
    assert isinstance(model.discriminator.features_extractor, NatureCNN)  # the authors' separate trunk
    model.learn(128)
    for key in ("train/divergence", "train/divergence_heldout", "train/disc_active_fraction"):
        assert np.isfinite(model.logger.name_to_value[key]), key


def test_table1_plan_covers_the_papers_games() -> None:
    import csv

    from sb3_ppodice.experiments.plan import load_spec

    repo = Path(__file__).resolve().parents[2]
    with open(repo / "sb3_ppodice" / "sweeps" / "data" / "paper_atari_table1.csv") as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    games = list(dict.fromkeys(row["env"].removesuffix("NoFrameskip-v4") for row in rows))
    assert len(games) == 19 and len(rows) == 38
    # validated as `sweep run --dry-run` does (every env id known to gymnasium once ale-py registered them); the
    # plan's per-run checks build each game once and are left to the dry run
    spec = load_spec(str(repo / "sb3_ppodice" / "sweeps" / "atari_table1.yml"))
    assert list(spec.envs) == [f"{game}NoFrameskip-v4" for game in games]
    assert list(spec.seeds) == list(range(10)) and set(spec.n_timesteps.values()) == {10_000_000}
    assert set(spec.algorithms) == {"ppo", "ppodice"}
    # the reference block read the file: every game for both algorithms, the paper's values as written
    assert spec.reference["source"].startswith("Touati et al. (UAI 2020), Table 1")
    assert len(spec.reference["values"]) == 38
    assert spec.reference["values"][0] == {"env": "AirRaidNoFrameskip-v4", "algorithm": "ppo", "mean": 4305.0, "se": 638.15}


def test_evaluate_builds_the_runs_atari_env(trained: PPODICE, tmp_path: Path) -> None:
    """``sb3-ppodice evaluate`` on a sweep's run folder: AtariWrapper, 4 frames and channels first, as in training."""
    import yaml
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecTransposeImage

    from sb3_ppodice.experiments.evaluate import evaluate

    trained.save(tmp_path / "model.zip")
    hyperparams = {
        "policy": "CnnPolicy",
        "n_envs": 2,
        "n_timesteps": 256,
        "env_wrapper": ["stable_baselines3.common.atari_wrappers.AtariWrapper"],
        "frame_stack": 4,
    }
    config = {"algo": "ppodice", "env_id": ENV_ID, "hyperparams": hyperparams}
    (tmp_path / "config.yml").write_text(yaml.safe_dump(config))
    ours = evaluate(tmp_path / "model.zip", n_episodes=1, seed=3)
    env = VecTransposeImage(VecFrameStack(make_atari_env(ENV_ID, n_envs=1, seed=3), n_stack=4))
    env.seed(3)
    returns, _ = evaluate_policy(trained, env, 1, deterministic=True, return_episode_rewards=True)
    assert ours.env_id == ENV_ID and ours.mean == returns[0]  # a whole game of Pong: -21 to 21
