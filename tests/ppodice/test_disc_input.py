"""disc_input="policy_features": the discriminator reads the policy's detached actor features."""

import pytest
import torch as th

from sb3_ppodice import PPODICE

SMALL = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")


def test_on_flat_observations_it_is_the_observation_discriminator_bit_for_bit() -> None:
    # an MLP policy's features extractor flattens the observation: the discriminator reads the same numbers
    models = [
        PPODICE("MlpPolicy", "CartPole-v1", disc_input=mode, **SMALL).learn(192) for mode in ("observation", "policy_features")
    ]
    for a, b in zip(models[0].policy.parameters(), models[1].policy.parameters()):
        assert th.equal(a, b)
    for a, b in zip(models[0].discriminator.parameters(), models[1].discriminator.parameters()):
        assert th.equal(a, b)
    assert models[1].disc_trainer.fast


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
        ({"disc_input": "features"}, r"disc_input='features'.*\('observation', 'policy_features'\)"),
        ({"disc_input": "policy_features", "disc_features_extractor_class": th.nn.Flatten}, "disc_features_extractor_class"),
    ],
)
def test_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PPODICE("MlpPolicy", "Pendulum-v1", **kwargs)
