"""
The PPO-DICE discriminator ``g_psi(s, a)``, the action representations it reads, and the batches it is trained on.

* Box, MultiDiscrete, MultiBinary actions: an MLP on ``concat(features(s), rep(a))`` with one output, where
  ``rep(a)`` is the raw (unclipped) action, the concatenated one-hot codes, or the binary vector.
* Discrete actions: a Q-style head with one output per action, ``g(s, a) = Q(s)[a]``. Feeding it a
  probability vector instead of a one-hot code gives ``E_{a ~ pi}[g(s, a)]`` exactly.
* ``state_only``: ``g(s)``, no action input (``divergence_estimator="chain"``: the discriminator of the state part).
* Image observations get a CNN trunk of their own (SB3's ``NatureCNN``), Dict observations a
  ``CombinedExtractor``; the discriminator never shares weights with the policy.

The steps that train it are in :mod:`sb3_ppodice.ppodice.disc_trainer`.
"""

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space, preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, FlattenExtractor, NatureCNN
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from sb3_ppodice.ppodice.moved_names import moved_attribute

_FAST_ACTIVATIONS = (nn.ReLU, nn.Tanh, nn.LeakyReLU, nn.ELU)


def action_rep_dim(action_space: spaces.Space) -> int:
    """
    Size of the action representation the discriminator reads.

    :param action_space: Box, Discrete, MultiDiscrete or MultiBinary
    :return: Number of features
    """
    if isinstance(action_space, spaces.Box):
        return int(np.prod(action_space.shape))
    if isinstance(action_space, spaces.Discrete):
        return int(action_space.n)
    if isinstance(action_space, spaces.MultiDiscrete):
        return int(np.sum(action_space.nvec))
    if isinstance(action_space, spaces.MultiBinary):
        return int(np.prod(action_space.shape))
    raise ValueError(f"Unsupported action space {action_space}, expected Box, Discrete, MultiDiscrete or MultiBinary")


def action_representation(action_space: spaces.Space, actions: th.Tensor) -> th.Tensor:
    """
    Encode stored actions as the discriminator reads them.

    :param action_space: The action space
    :param actions: Actions as stored in the rollout buffer, shape ``(n, action_dim)`` (or ``(n,)``)
    :return: Float tensor of shape ``(n, action_rep_dim(action_space))``
    """
    n = actions.shape[0]
    if isinstance(action_space, spaces.Box):
        return actions.reshape(n, -1).float()
    if isinstance(action_space, spaces.Discrete):
        return nn.functional.one_hot(actions.reshape(n).long(), int(action_space.n)).float()
    if isinstance(action_space, spaces.MultiDiscrete):
        cols = actions.reshape(n, -1).long()
        return th.cat(
            [nn.functional.one_hot(cols[:, i], int(k)).float() for i, k in enumerate(action_space.nvec.flatten())], dim=1
        )
    if isinstance(action_space, spaces.MultiBinary):
        return actions.reshape(n, -1).float()
    raise ValueError(f"Unsupported action space {action_space}")


def default_features_extractor(observation_space: spaces.Space) -> tuple[type[BaseFeaturesExtractor], dict]:
    """
    The discriminator's own features extractor, chosen like SB3's policy aliases choose theirs.

    :param observation_space: Observation space
    :return: Extractor class and its keyword arguments
    """
    if isinstance(observation_space, spaces.Dict):
        return CombinedExtractor, {}
    if is_image_space(observation_space, check_channels=False, normalized_image=False):
        # The authors' Atari discriminator: a separate Nature-CNN-like trunk with 512 hidden units.
        return NatureCNN, {"features_dim": 512}
    return FlattenExtractor, {}


class Discriminator(nn.Module):
    """
    ``g_psi(s, a)``.

    :param observation_space: Observation space
    :param action_space: Action space
    :param net_arch: Hidden layer sizes of the MLP head
    :param activation_fn: Activation between hidden layers
    :param features_extractor_class: Features extractor (default: chosen from the observation space)
    :param features_extractor_kwargs: Its keyword arguments
    :param normalize_images: Divide image observations by 255, as SB3 policies do
    :param state_only: ``g(s)`` without an action input (its action representation is 0 wide)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict | None = None,
        normalize_images: bool = True,
        state_only: bool = False,
    ) -> None:
        super().__init__()
        self.observation_space = observation_space
        self.action_space = action_space
        self.normalize_images = normalize_images
        self.state_only = state_only
        if features_extractor_class is None:
            features_extractor_class, default_kwargs = default_features_extractor(observation_space)
            features_extractor_kwargs = {**default_kwargs, **(features_extractor_kwargs or {})}
        self.features_extractor = features_extractor_class(observation_space, **(features_extractor_kwargs or {}))
        self.q_head = isinstance(action_space, spaces.Discrete) and not state_only
        self.rep_dim = 0 if state_only else action_rep_dim(action_space)
        in_dim = self.features_extractor.features_dim + (0 if self.q_head else self.rep_dim)
        out_dim = self.rep_dim if self.q_head else 1

        layers: list[nn.Module] = []
        last = in_dim
        for width in net_arch:
            layers += [nn.Linear(last, width), activation_fn()]
            last = width
        layers.append(nn.Linear(last, out_dim))
        self.net = nn.Sequential(*layers)
        self.linears = [m for m in self.net if isinstance(m, nn.Linear)]
        self.activation_fn = activation_fn
        # The authors' init: orthogonal, gain sqrt(2), zero bias (output layer gain 1).
        for i, lin in enumerate(self.linears):
            nn.init.orthogonal_(lin.weight, gain=np.sqrt(2) if i < len(self.linears) - 1 else 1.0)
            nn.init.zeros_(lin.bias)

    @property
    def supports_fast_path(self) -> bool:
        """Whether the hand-written forward/backward applies (parameter-free extractor; ReLU, Tanh, LeakyReLU, ELU)."""
        no_extractor_params = not any(True for _ in self.features_extractor.parameters())
        return no_extractor_params and issubclass(self.activation_fn, _FAST_ACTIVATIONS)

    def extract(self, obs: PyTorchObs) -> th.Tensor:
        """
        Preprocess (one-hot, image scaling) and extract features.

        :param obs: Observations as a tensor or a dict of tensors
        :return: Features, shape ``(n, features_dim)``
        """
        preprocessed = preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images)
        return self.features_extractor(preprocessed)

    def forward_features(self, features: th.Tensor, rep: th.Tensor) -> th.Tensor:
        """
        :param features: Output of :meth:`extract`
        :param rep: Action representation (see :func:`action_representation`), or policy probabilities
            for a Discrete action space
        :return: ``g``, shape ``(n,)``
        """
        if self.q_head:
            return (self.net(features) * rep).sum(dim=-1)
        return self.net(th.cat([features, rep], dim=-1)).squeeze(-1)

    def forward(self, obs: PyTorchObs, rep: th.Tensor) -> th.Tensor:
        return self.forward_features(self.extract(obs), rep)

    def orthogonality_penalty(self) -> th.Tensor:
        """``sum_W ||W W^T o (1 - I)||_F^2`` over the MLP's weight matrices (the authors' regulariser)."""
        total = th.zeros((), device=self.linears[0].weight.device)
        for lin in self.linears:
            gram = lin.weight @ lin.weight.T
            total = total + (gram - th.diag_embed(th.diagonal(gram))).pow(2).sum()
        return total


class DiscBatch(NamedTuple):
    """One discriminator batch: the three blocks ``(s0, a0)``, ``(s, a)``, ``(s', a')``, stacked."""

    obs: PyTorchObs  # observations of the three blocks concatenated along the batch axis
    rep: th.Tensor  # action representations of the three blocks, detached (0 wide for a state-only discriminator)
    n0: int
    n: int
    # the s' block's weights w_i in the residual g(s_i) - gamma * w_i * g(s'_i), detached (None: all 1). The chain
    # rule's state part weighs each stored transition by pi_theta(a_i|s_i) / pi_old(a_i|s_i) (docs/algorithm.md)
    next_weight: th.Tensor | None = None


class DiscEstimate(NamedTuple):
    """The divergence estimate at the current ``psi`` and what the policy regulariser needs from it."""

    estimate: th.Tensor
    g: th.Tensor  # discriminator outputs on the stacked batch
    d_rep: th.Tensor | None  # dD/drep on the stacked batch (pathwise / exact expectation), if requested
    d_next_weight: th.Tensor | None = None  # dD/dw on the s' block, when the batch has next_weight


class DiscHealth(NamedTuple):
    """What the discriminator looks like on a batch it has not been trained on (see :meth:`DiscriminatorTrainer.health`)."""

    estimate: float  # D_hat on the batch
    active_fraction: float  # fraction of the MLP's hidden units active on at least one row (NaN: none, linear)
    dead_layers: int  # hidden layers with no active unit: the output no longer depends on the input
    constant: bool  # g is the same on rows that differ (to rounding), so D_hat is 0 and its gradient too
    # per hidden layer, each unit's mean activation slope over the rows divided by the layer's mean (ReDo's score)
    unit_scores: tuple[th.Tensor, ...] = ()
    # the effective share of the stored transitions that carry the estimate (divergences.effective_share)
    ess: float = float("nan")

    @property
    def dead(self) -> bool:
        """Whether the discriminator can no longer tell anything apart (the regulariser is off)."""
        return self.dead_layers > 0 or self.constant


def __getattr__(name: str) -> Any:
    """Names that moved to another module of the algorithm still import, with a warning."""
    return moved_attribute(__name__, name)
