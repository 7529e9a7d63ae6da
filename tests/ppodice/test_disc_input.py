"""disc_input: the discriminator reads the observations, the policy's detached actor features, or ("auto") the
features where the observations hold an image."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_ppodice import PPODICE
from sb3_ppodice.ppodice.settings import resolve_disc_input

from image_helpers import IMAGE, ImageEnv
from model_zip_helpers import saved_before

SMALL = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")


def test_the_discriminator_reads_the_standardised_features() -> None:
    model = PPODICE("MlpPolicy", "CartPole-v1", disc_input="policy_features", **SMALL).learn(192)
    rms = model.disc_feature_rms
    assert rms is not None and rms.mean.shape == (4,)
    assert rms.count == pytest.approx(3 * 64 + 1e-4)  # each update's rollout, once (by the health check)
    obs = th.randn(5, 4) * 3
    expected = th.clamp((obs - th.tensor(rms.mean).float()) / th.tensor(np.sqrt(rms.var + 1e-8)).float(), -10, 10)
    assert th.allclose(model._disc_inputs(obs, None), expected)
    assert model.disc_trainer.fast
    assert PPODICE("MlpPolicy", "CartPole-v1", disc_input="observation", **SMALL).disc_feature_rms is None


def test_the_statistics_are_of_the_rollouts_features() -> None:
    # CartPole's MLP features extractor flattens: one update's statistics are the rollout's observations' own
    model = PPODICE("MlpPolicy", "CartPole-v1", disc_input="policy_features", **SMALL).learn(64)
    observations = model.rollout_buffer.observations.reshape(-1, 4)
    assert np.allclose(model.disc_feature_rms.mean, observations.mean(axis=0), atol=1e-6)
    assert np.allclose(model.disc_feature_rms.var, observations.var(axis=0), rtol=1e-3)


def test_the_discriminator_follows_the_policys_features() -> None:
    model = PPODICE("MlpPolicy", "Pendulum-v1", disc_input="policy_features", **SMALL)
    obs = th.randn(5, 3)
    with th.no_grad():
        expected = model.policy.pi_features_extractor(obs)
    assert th.equal(model._disc_obs(obs), expected)
    assert not model._disc_obs(obs).requires_grad


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"disc_input": "features"}, r"disc_input='features'.*\('auto', 'observation', 'policy_features'\)"),
        ({"disc_input": "policy_features", "disc_features_extractor_class": th.nn.Flatten}, "disc_features_extractor_class"),
        (
            {"disc_input": "policy_features", "disc_features_extractor_kwargs": {"a": 1}},
            r"disc_features_extractor_kwargs=\{'a': 1\}",
        ),
    ],
)
def test_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PPODICE("MlpPolicy", "Pendulum-v1", **kwargs)


FLAT = spaces.Box(-1, 1, (3,), np.float32)


@pytest.mark.parametrize(
    "space, extractor, expected",
    [
        (IMAGE, None, "policy_features"),
        (spaces.Dict({"image": IMAGE, "vector": FLAT}), None, "policy_features"),
        (FLAT, None, "observation"),
        (spaces.Dict({"a": FLAT, "b": spaces.Discrete(3)}), None, "observation"),
        (spaces.Discrete(4), None, "observation"),
        (IMAGE, FlattenExtractor, "observation"),  # a features extractor of its own: the user asked for observations
    ],
)
def test_auto_reads_the_policys_features_only_on_images(space: spaces.Space, extractor: type | None, expected: str) -> None:
    assert resolve_disc_input("auto", space, extractor) == expected
    # keyword arguments for the discriminator's own extractor ask for it too
    assert resolve_disc_input("auto", space, None, {"features_dim": 64}) == "observation"
    for mode in ("observation", "policy_features"):
        assert resolve_disc_input(mode, space, None) == mode


def test_the_default_on_images_is_an_mlp_on_the_policys_cnn_features() -> None:
    model = PPODICE("CnnPolicy", ImageEnv(), n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu",
                    policy_kwargs={"features_extractor_kwargs": {"features_dim": 16}})  # fmt: skip
    assert model.disc_input == "policy_features" and model.disc_trainer.fast
    assert model.discriminator.features_extractor.features_dim == 16  # the policy's features, flat
    assert not any(isinstance(layer, th.nn.Conv2d) for layer in model.discriminator.modules())
    model.learn(64)
    assert np.isfinite(model.logger.name_to_value["train/divergence_heldout"])


def test_the_default_on_flat_observations_is_the_observation_discriminator() -> None:
    model = PPODICE("MlpPolicy", "Pendulum-v1", **SMALL)
    assert model.disc_input == "observation"


def test_the_resolved_value_is_saved(tmp_path) -> None:
    model = PPODICE("CnnPolicy", ImageEnv(), n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu",
                    policy_kwargs={"features_extractor_kwargs": {"features_dim": 16}})  # fmt: skip
    model.learn(32)
    model.save(tmp_path / "model.zip")
    loaded = PPODICE.load(tmp_path / "model.zip", device="cpu")
    assert loaded.disc_input == "policy_features"
    assert loaded.disc_feature_rms.count == model.disc_feature_rms.count == pytest.approx(32 + 1e-4)
    assert np.array_equal(loaded.disc_feature_rms.mean, model.disc_feature_rms.mean)
    for a, b in zip(model.discriminator.parameters(), loaded.discriminator.parameters()):
        assert th.equal(a, b)


class _TwoPasses(PPODICE):
    """The discriminator's inputs from a pass of their own, as before they were taken from the policy's pass."""

    def _evaluate_with_distribution(self, obs, actions):  # type: ignore[no-untyped-def]
        out = super()._evaluate_with_distribution(obs, actions)
        return out._replace(sample_0=None if out.sample_0 is None else out.sample_0._replace(features=None))

    def _sample(self, obs, generator=None):  # type: ignore[no-untyped-def]
        return super()._sample(obs, generator)._replace(features=None)


@pytest.mark.parametrize(
    "action_space, initial_states",
    [
        (spaces.Discrete(3), "rollout"),
        (spaces.MultiDiscrete([2, 3]), "rollout"),
        (spaces.Box(-1, 1, (2,), np.float32), "rollout"),
        (spaces.Discrete(3), "episode_starts"),  # s0 are other states than s: their features are their own
    ],
    ids=["discrete", "multidiscrete", "box", "episode_starts"],
)
def test_features_taken_from_the_policys_pass_change_nothing(action_space: spaces.Space, initial_states: str) -> None:
    models = []
    for cls in (PPODICE, _TwoPasses):
        env = ImageEnv(action_space)
        env.observation_space.seed(0)
        model = cls("CnnPolicy", env, n_steps=32, batch_size=16, n_epochs=2, seed=0, device="cpu", dice_lambda=0.5,
                    initial_states=initial_states,
                    policy_kwargs={"features_extractor_kwargs": {"features_dim": 16}})  # fmt: skip
        models.append(model.learn(64))
    for a, b in zip(models[0].policy.parameters(), models[1].policy.parameters()):
        assert th.equal(a, b)
    for a, b in zip(models[0].discriminator.parameters(), models[1].discriminator.parameters()):
        assert th.equal(a, b)
    keys = ("train/divergence", "train/divergence_heldout", "train/divergence_minibatch")
    assert [models[0].logger.name_to_value[k] for k in keys] == [models[1].logger.name_to_value[k] for k in keys]


def test_an_image_model_saved_before_auto_keeps_its_own_cnn(tmp_path) -> None:
    model = PPODICE("CnnPolicy", ImageEnv(), n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu",
                    disc_input="observation")  # fmt: skip
    model.save(tmp_path / "new.zip")
    saved_before(tmp_path / "new.zip", tmp_path / "old.zip", ("disc_input", "disc_feature_rms"))
    old = PPODICE.load(tmp_path / "old.zip", env=ImageEnv(), device="cpu")
    assert old.disc_input == "observation" and old.disc_feature_rms is None
    for a, b in zip(model.discriminator.parameters(), old.discriminator.parameters()):
        assert th.equal(a, b)
    old.learn(32)


def test_a_policy_features_model_saved_without_statistics_reads_raw_features(tmp_path) -> None:
    model = PPODICE("CnnPolicy", ImageEnv(), n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu",
                    policy_kwargs={"features_extractor_kwargs": {"features_dim": 16}})  # fmt: skip
    model.save(tmp_path / "new.zip")
    saved_before(tmp_path / "new.zip", tmp_path / "old.zip", ("disc_feature_rms",))
    old = PPODICE.load(tmp_path / "old.zip", env=ImageEnv(), device="cpu")
    assert old.disc_input == "policy_features" and old.disc_feature_rms is None
    features = th.rand(3, 16) * 50  # a fresh standardisation would clip these at 10
    assert th.equal(old._disc_inputs(th.zeros(3, 36, 36, 3), features), features)
    old.learn(32)


def test_the_statistics_weigh_the_old_rollouts_as_a_window() -> None:
    from sb3_ppodice.ppodice.disc_inputs import DISC_FEATURE_WINDOW

    model = PPODICE("MlpPolicy", "CartPole-v1", disc_input="policy_features", **SMALL)
    rms = model.disc_feature_rms
    rms.count = 10.0**9  # as after a very long run
    rows = th.ones(64, 4) * 7.0
    model._disc_inputs(rows, rows, update_stats=True)
    assert rms.count == DISC_FEATURE_WINDOW * 64 + 64
    assert np.allclose(rms.mean, 7.0 / (DISC_FEATURE_WINDOW + 1))  # the old mean, 0, weighs as 100 rollouts
